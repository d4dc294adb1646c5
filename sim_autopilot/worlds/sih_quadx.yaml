# PX4 SITL (SIH) reproduced, for missions without a UGV: PX4's SIH airframe 10040 and PX4 SITL's
# EKF, whose estimate strays from SIH's truth more than a real vehicle's (scripts/px4_ekf_error.py:
# its velocity 0.15-0.34 m/s rms off horizontally, 0.11-0.23 vertically, for 2.6-6.3 s at a time;
# its height up to 1 m off, and pulled back to the truth by SIH's distance sensor once landed, at
# 0.1-0.4 m/s for seconds: PX4's land detector waits for that). The UGV is parked out of the way.
# scripts/compare_px4_sitl.py flies missions on this world and on PX4 SITL side by side.
version: 1
uav:
  airframe: sih-quadx
  start: {on_ugv: false}
  estimator_error:
    pos_vertical_sigma_m: 0.6
    vel_horizontal_sigma_m_s: 0.15
    vel_vertical_sigma_m_s: 0.1
    correlation_time_s: 4.0
    pos_correlation_time_s: 20.0
    ground_converge_m_s: 0.25
ugv:
  motion: null
  start: {north_m: -40.0, east_m: -40.0}
