"""The vehicle's mode from PX4's HEARTBEAT and CURRENT_MODE: one source at a time, and its failsafes."""

from offboard_lander.vehicle.mode_reports import CURRENT_MODE_FRESH_S, MAV_STATE_CRITICAL, ModeReports

OFFBOARD, HOLD, LAND = 6 << 16, (4 << 16) | (3 << 24), (4 << 16) | (6 << 24)  # PX4's custom_mode
ARMED, ACTIVE = 128 | 1, 4  # base_mode (armed, custom mode enabled); system_status MAV_STATE_ACTIVE


def test_a_heartbeat_read_after_a_newer_current_mode_does_not_overwrite_it():
    m = ModeReports()
    m.current_mode(10.0, HOLD, HOLD)  # the goto's end
    m.current_mode(10.01, OFFBOARD, OFFBOARD)  # the landing's restart
    m.heartbeat_heard(10.02, ARMED, HOLD, ACTIVE)  # sent during the Hold, read last
    assert (m.mode, m.mode_t_s) == ("OFFBOARD", 10.01) and m.heartbeat == (True, "HOLD")
    m.heartbeat_heard(10.01 + CURRENT_MODE_FRESH_S + 0.1, ARMED, LAND, ACTIVE)  # CURRENT_MODE fell silent
    assert m.mode == "LAND"


def test_without_current_mode_the_heartbeat_gives_the_mode_and_the_failsafe_out_of_offboard_only():
    m = ModeReports()
    m.heartbeat_heard(1.0, ARMED, OFFBOARD, MAV_STATE_CRITICAL)
    assert m.mode == "OFFBOARD" and not m.failsafe  # some PX4 raise it for a warning
    m.heartbeat_heard(2.0, ARMED, HOLD, MAV_STATE_CRITICAL)
    assert m.mode == "HOLD" and m.failsafe


def test_current_mode_says_a_failsafe_flies_when_its_mode_is_not_the_intended_one():
    m = ModeReports()
    m.current_mode(1.0, HOLD, OFFBOARD)  # PX4's offboard-loss Hold
    assert m.failsafe
    m.heartbeat_heard(1.5, ARMED, HOLD, ACTIVE)  # the heartbeat has no say once CURRENT_MODE intends
    assert m.failsafe
    m.current_mode(2.0, HOLD, HOLD)  # the pilot's Hold
    assert not m.failsafe and m.mode == "HOLD"
