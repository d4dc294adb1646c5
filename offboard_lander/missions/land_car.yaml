# Land on a car's roof (sim_autopilot/worlds/car.yaml): take off from the roof, chase the car on its
# GPS position, land on it at up to 10 m/s. URLs are the simulator's defaults (`offboard-lander sim
# --world car.yaml`); point them at a real PX4 and car to fly it.
version: 1
name: land_car
uav:
  connection: udpin://0.0.0.0:14540
  system_id: 1
  camera: {url: http://127.0.0.1:8090/camera.mjpg, latency_s: 0.03}
  emergency: hold_then_land
  actions:
    - {action: takeoff, altitude_m: 7.0, expected_s: 25}
    - {action: land_on_ugv, expected_s: 90}
ugv:
  connection: udpin://0.0.0.0:14541
  system_id: 2
  deck_height_m: 1.5
  max_speed_m_s: 10.0
  clearance_m: 3.5
marker: {dictionary: DICT_4X4_50, id: 16, size_m: 1.0, nested: {id: 3, size_m: 0.15}}
landing:
  preset: default
  overrides: {search_speed_m_s: 14.0, max_horizontal_speed_m_s: 14.0}
