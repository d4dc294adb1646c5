"""The built-in simulator: a PX4 quadrotor and a UGV that MAVSDK cannot tell from real ones.

Layers, innermost first:
- physics (``multicopter``, ``ugv``, ``wind``, ``world``): integer ticks, truth only;
- PX4 behaviour (``px4_model``, ``rover_model``, ``position_control``): modes, commands,
  failsafes and setpoint handling, with no MAVLink in it;
- ways in: ``mavlink`` (the real-time UDP endpoints) and, later, the in-process vehicle of the
  lockstep runner. Both drive the same model, so both behave identically.
"""
