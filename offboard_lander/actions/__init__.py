"""Actions: thin async shells around pure cores, flown through the Vehicle interface."""
