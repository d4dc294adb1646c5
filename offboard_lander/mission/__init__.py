"""Mission files: what each robot does, in order, with its parameters and expected durations."""
