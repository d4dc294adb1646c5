# Up to 15 m, a 60 m leg at 5 m/s, and PX4's land from 15 m (scripts/compare_px4_sitl.py).
version: 1
name: high_long_leg
uav:
  actions:
    - {action: takeoff, altitude_m: 15.0, expected_s: 30}
    - {action: goto, north_m: 60.0, east_m: 0.0, altitude_m: 15.0, speed_m_s: 5.0, expected_s: 30}
    - {action: land, expected_s: 40}
