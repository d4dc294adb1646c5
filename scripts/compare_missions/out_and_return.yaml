# Out to a point, then PX4's Return (climb to RTL_RETURN_ALT, fly home, land) (scripts/compare_px4_sitl.py).
version: 1
name: out_and_return
uav:
  actions:
    - {action: takeoff, altitude_m: 7.0, expected_s: 25}
    - {action: goto, north_m: 15.0, east_m: 15.0, altitude_m: 7.0, expected_s: 25}
    - {action: return, expected_s: 90}
