# The paper's scenario at a UGV speed of 0.0 m/s: the UAV rests on the UGV's deck at (0, 0); the
# UGV drives north from 3 s after the UAV lifts off.
version: 1
seed: 1
ugv:
  motion:
    start: {after_uav_liftoff_s: 3.0}
    segments:
      - {type: constant, speed_m_s: 0.0, duration_s: 3600}
