"""The simulator's one exception type."""


class SimError(Exception):
    """Something the simulator cannot do, with what failed and how to fix it."""


class WorldFileError(SimError):
    """A world file that cannot be used: names the file, the field path and what was expected."""
