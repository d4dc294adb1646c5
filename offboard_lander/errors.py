"""Exception types of the application, one per subsystem."""


class LanderError(Exception):
    """Base of the application's errors: says what failed and how to fix it."""


class LinkError(LanderError):
    """The vehicle link: connection, discovery, commands that were refused or timed out."""


class ScenarioError(LanderError):
    """A scripted flight did not do what it should (with the measured figures)."""
