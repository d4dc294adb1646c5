# UAV-only offboard velocity steps at small and moderate speeds, climbs and descents between holds:
# how closely each follows a velocity setpoint (scripts/compare_px4_sitl.py).
version: 1
name: velocity_steps
uav:
  actions:
    - {action: takeoff, altitude_m: 5.0, expected_s: 20}
    - action: velocity
      expected_s: 40
      steps:
        - {north_m_s: 0.2, duration_s: 5}
        - {east_m_s: -0.2, duration_s: 5}
        - {north_m_s: 1.0, duration_s: 4}
        - {duration_s: 3}
        - {up_m_s: 0.5, duration_s: 4}
        - {duration_s: 2}
        - {north_m_s: -0.5, east_m_s: 0.5, up_m_s: -0.5, duration_s: 4}
        - {duration_s: 3}
    - {action: hold, duration_s: 3.0, expected_s: 3}
    - {action: land, expected_s: 25}
