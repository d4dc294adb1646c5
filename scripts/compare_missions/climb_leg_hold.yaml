# Low takeoff, a leg that climbs 7 m on the way, a hold, a leg back at height (scripts/compare_px4_sitl.py).
version: 1
name: climb_leg_hold
uav:
  actions:
    - {action: takeoff, altitude_m: 4.0, expected_s: 20}
    - {action: goto, north_m: 0.0, east_m: 20.0, altitude_m: 11.0, speed_m_s: 3.0, expected_s: 25}
    - {action: hold, duration_s: 5.0, expected_s: 5}
    - {action: goto, north_m: 0.0, east_m: 0.0, altitude_m: 11.0, speed_m_s: 3.0, expected_s: 25}
    - {action: land, expected_s: 40}
