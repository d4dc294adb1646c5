# A car: a roof of 4.5 x 1.8 m at 1.5 m, a 1 m marker on it (with a 0.15 m one nested in its
# centre). The UAV rests on the roof at (0, 0); from 3 s after it lifts off the car drives north at
# 5 m/s (its top speed 15 m/s, at most 3 m/s^2). PX4's limits are the ones the preflight of
# missions/land_car.yaml recommends (`offboard-lander fly --set-params`).
version: 1
seed: 1
uav:
  params: {MPC_XY_VEL_MAX: 15.0, LNDMC_XY_VEL_MAX: 11.0}
ugv:
  shape: {length_m: 4.5, width_m: 1.8, height_m: 1.5, max_speed_m_s: 15.0, max_accel_m_s2: 3.0, max_yaw_rate_deg_s: 30.0}
  marker: {size_m: 1.0, border_m: 0.1, nested: {id: 3, size_m: 0.15}}
  motion:
    start: {after_uav_liftoff_s: 3.0}
    segments:
      - {type: constant, speed_m_s: 5.0, duration_s: 3600}
