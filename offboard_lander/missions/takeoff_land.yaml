# Take off to 7 m, fly to a point and back, land. No camera and no UGV: it flies any PX4.
version: 1
name: takeoff_land
uav:
  connection: udpin://0.0.0.0:14540
  system_id: 1
  emergency: hold_then_land
  actions:
    - {action: takeoff, altitude_m: 7.0, expected_s: 25}
    - {action: goto, north_m: 10.0, east_m: 5.0, altitude_m: 7.0, expected_s: 15}
    - {action: hold, duration_s: 2.0, expected_s: 2}
    - {action: goto, north_m: 0.0, east_m: 0.0, altitude_m: 7.0, expected_s: 15}
    - {action: land, expected_s: 20}
