# The default world, spelled out: every field at its default value. The paper's scenario: the
# UAV (Holybro X500) rests on the UGV's deck (Clearpath Husky A200) at (0, 0); the UGV drives
# north at 0.4 m/s from 3 s after the UAV lifts off.
version: 1
seed: 1
physics_hz: 200           # PX4 SIH runs its physics at 250 Hz
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
uav:
  airframe: x500            # or sih-quadx (PX4's SIH airframe 10040)
  start: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0, on_ugv: true}
  params: {}                # PX4 parameter overrides, e.g. {MIS_TAKEOFF_ALT: 7.0}
  estimator_error:          # what the UAV reports = truth + this slow, seeded error
    enabled: true
    pos_horizontal_sigma_m: 0.3
    pos_vertical_sigma_m: 0.3
    vel_horizontal_sigma_m_s: 0.05
    vel_vertical_sigma_m_s: 0.05
    correlation_time_s: 20.0
  ready_after_s: 3.7        # PX4's preflight checks pass this long after boot
  healthy: true
ugv:
  shape: {length_m: 0.99, width_m: 0.67, height_m: 0.39, max_speed_m_s: 1.0, max_accel_m_s2: 1.0, max_yaw_rate_deg_s: 115.0}
  start: {north_m: 0.0, east_m: 0.0, heading_deg: 0.0}
  motion:                   # or null: driven over MAVLink only
    start: {after_uav_liftoff_s: 3.0}   # or {at_s: 0.0}
    loop: false
    segments:               # constant, turn, accelerate, stop, waypoints
      - {type: constant, speed_m_s: 0.4, duration_s: 3600}
  gps: {sigma_m: 1.0, correlation_time_s: 60.0, vel_sigma_m_s: 0.05}
  marker: {dictionary: DICT_4X4_50, id: 16, size_m: 0.4, border_m: 0.1, offset_forward_m: 0.0, offset_right_m: 0.0, nested: {id: 3, size_m: 0.06}}
camera:                     # the UAV's downward camera
  {width_px: 640, height_px: 480, hfov_deg: 82.0, rate_hz: 30.0, mount_offset_m: [0.0, 0.0, -0.10],
   latency_s: 0.03, exposure_s: 0.008, noise_sigma: 3.0, jpeg_quality: 85}
wind: {mean_north_m_s: 0.0, mean_east_m_s: 0.0, gust_sigma_m_s: 0.3, gust_time_s: 3.0}
telemetry:
  rates_hz: {}              # override PX4's default stream rates, e.g. {ATTITUDE: 50}
faults: []                  # what goes wrong, and when: sim_autopilot/fault_spec.py
