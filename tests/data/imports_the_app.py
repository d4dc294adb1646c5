"""A module that imports the app (tests/test_architecture.py checks that its detector sees it)."""

from offboard_lander.trial import run_trial  # noqa: F401
