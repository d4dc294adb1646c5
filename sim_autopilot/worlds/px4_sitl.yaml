# External-UAV mode (`offboard-lander sim --external-uav udpout:127.0.0.1:<18570+N>`): the UAV is a
# real PX4 SITL with SIH physics, whose ground is flat and knows nothing of the UGV. So the UGV is a
# moving landing pad at ground level (deck height 0), the Husky's footprint, with the paper's marker.
# The UAV stands on the pad at PX4's home (the world's home is taken from PX4's ground truth); the
# pad drives north at 0.4 m/s from 3 s after the UAV lifts off: the paper's scenario.
version: 1
seed: 1
ugv:
  shape: {length_m: 0.99, width_m: 0.67, height_m: 0.0}
  start: {north_m: 0.0, east_m: 0.0, heading_deg: 0.0}
  motion:
    start: {after_uav_liftoff_s: 3.0}
    segments:
      - {type: constant, speed_m_s: 0.4, duration_s: 3600}
