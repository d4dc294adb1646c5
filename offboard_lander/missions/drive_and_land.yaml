# Both robots: the UGV drives north at 0.6 m/s, then turns east, while the UAV takes off and lands
# on it. For a world whose UGV has no scripted motion (sim_autopilot/worlds/ugv_driven.yaml).
version: 1
name: drive_and_land
uav:
  connection: udpin://0.0.0.0:14540
  system_id: 1
  camera: {url: http://127.0.0.1:8090/camera.mjpg, latency_s: 0.03}
  actions:
    - {action: takeoff, altitude_m: 7.0, expected_s: 25}
    - {action: land_on_ugv, expected_s: 60}
ugv:
  connection: udpin://0.0.0.0:14541
  system_id: 2
  deck_height_m: 0.39
  actions:
    - {action: ugv_drive, speed_m_s: 0.6, heading_deg: 0, duration_s: 30, expected_s: 30}
    - {action: ugv_drive, speed_m_s: 0.6, heading_deg: 90, duration_s: 30, expected_s: 30}
