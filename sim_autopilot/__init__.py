"""The built-in simulator: a PX4 quadrotor and a UGV that MAVSDK cannot tell from real ones.

Layers, innermost first:
- physics (``multicopter``, ``ugv``, ``wind``, ``world``): integer ticks, truth only;
- PX4 behaviour (``px4_model``, ``rover_model``, ``position_control``): modes, commands,
  failsafes and setpoint handling, with no MAVLink in it;
- ways in: ``mavlink`` (the real-time UDP endpoints) and ``inprocess`` (the same PX4 called
  directly, for lockstep trials on a virtual clock). Both drive the same model, so both behave
  identically.

It never imports the app (offboard_lander): tests/test_architecture.py holds that.
"""
