"""The MAVLink ways into the simulator: a thin translation to and from the behaviour models."""

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported anywhere
