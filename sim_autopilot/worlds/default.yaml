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
  attitude_error:           # the reported attitude = truth + a slow bias per axis + noise
    {enabled: true, bias_sigma_deg: 0.3, yaw_bias_sigma_deg: 0.5, correlation_time_s: 30.0, noise_sigma_deg: 0.05}
  contact: {friction: 0.6, damping_ratio: 0.3, deflection_m: 0.005}   # its feet on a surface: slide, bounce, tip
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
  gps: {sigma_m: 1.0, alt_sigma_m: 1.5, correlation_time_s: 60.0, vel_sigma_m_s: 0.05, vel_noise_sigma_m_s: 0.05}
  marker: {dictionary: DICT_4X4_50, id: 16, size_m: 0.4, border_m: 0.1, offset_forward_m: 0.0, offset_right_m: 0.0, nested: {id: 3, size_m: 0.06}}
camera:                     # the UAV's downward camera (each imperfection can be set to ideal)
  width_px: 640
  height_px: 480
  hfov_deg: 82.0
  rate_hz: 30.0
  mount_offset_m: [0.0, 0.0, -0.10]
  distortion: [-0.08, 0.012, 0.0004, -0.0003, 0.0]   # the true lens (OpenCV's k1 k2 p1 p2 k3); zeros: a pinhole
  misalignment_sigma_deg: 0.6   # per axis, drawn per seed; 0: mounted true
  calibration_error:            # the lander's calibration against the truth, drawn per seed
    {enabled: true, focal_sigma: 0.005, principal_point_sigma_px: 1.0, distortion_sigma: [0.004, 0.002, 0.0002, 0.0002, 0.0]}
  latency_s: 0.038              # capture -> out of the camera (the missions configure 0.03)
  latency_jitter_s: 0.003
  stamps_capture_time: false    # true: frames carry their true capture time (no real camera does)
  perspective_ground: true      # false: the ground a flat texture sliding under the camera
  exposure_s: 0.008
  noise_sigma: 3.0
  jpeg_quality: 85
wind: {mean_north_m_s: 0.0, mean_east_m_s: 0.0, gust_sigma_m_s: 0.3, gust_time_s: 3.0}
telemetry:
  rates_hz: {}              # override PX4's default stream rates, e.g. {ATTITUDE: 50}
lockstep:                   # the real-time path's costs, spent in lockstep's virtual time (0/false: free)
  jpeg: true                # frames through JPEG at camera.jpeg_quality, as the MJPEG stream's
  decode_s: 0.0011          # the lander's JPEG decode
  detect_fixed_s: 0.0004    # a detection: this, plus ...
  detect_s_per_mpx: 0.0092  # ... this per megapixel searched, once per threshold window (a 640x480 full frame: 6 ms)
  telemetry_latency_s: 0.0013  # PX4's message -> the lander's loop
faults: []                  # what goes wrong, and when: sim_autopilot/fault_spec.py
