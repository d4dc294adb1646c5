# Short hops at low speed, a second's hold between them: where a velocity-commanded goto creeps
# (scripts/compare_px4_sitl.py).
version: 1
name: short_hops
uav:
  actions:
    - {action: takeoff, altitude_m: 3.0, expected_s: 20}
    - {action: goto, north_m: 3.0, east_m: 0.0, altitude_m: 3.0, speed_m_s: 1.0, expected_s: 15}
    - {action: hold, duration_s: 1.0, expected_s: 1}
    - {action: goto, north_m: 3.0, east_m: 3.0, altitude_m: 3.0, speed_m_s: 1.0, expected_s: 15}
    - {action: hold, duration_s: 1.0, expected_s: 1}
    - {action: goto, north_m: 0.0, east_m: 0.0, altitude_m: 3.0, speed_m_s: 1.0, expected_s: 15}
    - {action: land, expected_s: 20}
