"""Lockstep: offboard_lander's own actions flown in-process against the world, on virtual time.

No MAVLink and no wall clock: an asyncio loop whose clock jumps whenever every task waits, the
world stepped on that clock, the PX4 models called directly through the app's Vehicle
interface, and the camera's rendered frames through the app's real detector.
"""
