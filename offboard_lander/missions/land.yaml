# The paper's run: take off, go to (-10, 20) m at the search altitude, then land on the moving UGV.
# URLs are the simulator's defaults (`offboard-lander sim`); point them at a real PX4 to fly it
# (or override them: `offboard-lander fly --mission ... --connection URL --ugv URL --camera URL`).
version: 1
name: land
uav:
  connection: udpin://0.0.0.0:14540
  system_id: 1
  camera: {url: http://127.0.0.1:8090/camera.mjpg, latency_s: 0.03}
  emergency: hold_then_land   # on a failure, an abort or Ctrl-C; or: return
  actions:
    - {action: takeoff, altitude_m: 7.0, expected_s: 25}
    - {action: goto, north_m: -10.0, east_m: 20.0, altitude_m: 7.0, expected_s: 25}
    - {action: land_on_ugv, expected_s: 60}
ugv:
  connection: udpin://0.0.0.0:14541
  system_id: 2
  deck_height_m: 0.39
  max_speed_m_s: 1.0   # the deck's top speed while landing: the preflight holds PX4's limits to it
marker: {dictionary: DICT_4X4_50, id: 16, size_m: 0.4, nested: {id: 3, size_m: 0.06}}
landing:
  preset: default      # or: paper
  overrides: {}        # any landing parameter, e.g. {descent_speed_m_s: 0.5}
