"""offboard-lander: land a PX4 multirotor on a moving ground vehicle through MAVSDK offboard control."""

__version__ = "0.1.0"
