"""The MAVLink translation, in process: decoding, acks, parameters, streams, and garbage."""

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sim_helpers import airborne, world

from sim_autopilot.mavlink.endpoint import VehicleEndpoint, decode_setpoint, param_from_wire, param_to_wire
from sim_autopilot.mavlink.telemetry import MAV_TYPE_QUADROTOR, TelemetryEncoder
from sim_autopilot.modes import FlightMode
from sim_autopilot.params import ParamType
from sim_autopilot.setpoints import SetpointFrame
from sim_autopilot.world_file import DEFAULT_RATES_HZ

GCS = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)


def endpoint(w=None):
    w = w or world()
    enc = TelemetryEncoder(w.uav, 1, MAV_TYPE_QUADROTOR, w.home, w.uav.origin_ned_m, 0.0)
    return w, VehicleEndpoint(enc, DEFAULT_RATES_HZ)


def decode(frames):
    out = []
    for f in frames:
        p = mavlink.MAVLink(None)
        out.extend(p.parse_buffer(f) or [])
    return out


def send(ep, w, msg):
    return decode(ep.receive(msg.pack(GCS), w.time_s, 0.0))


def cmd(command, *params, target=1, comp=1):
    p = list(params) + [math.nan] * (7 - len(params))
    return GCS.command_long_encode(target, comp, command, 0, *p)


def sp_msg(mask, frame=mavlink.MAV_FRAME_LOCAL_NED, target=1):
    return GCS.set_position_target_local_ned_encode(
        0, target, 1, frame, mask, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0.5, 0.25
    )


def test_mavsdk_type_masks_decode_as_px4_reads_them():
    vel = decode_setpoint(sp_msg(0x09C7))  # set_velocity_ned: velocity + yaw
    assert vel.vel_m_s == (4, 5, 6) and vel.yaw_rad == 0.5
    assert all(math.isnan(v) for v in (*vel.pos_m, *vel.acc_m_s2, vel.yaw_rate_rad_s))
    pos = decode_setpoint(sp_msg(0x09F8))  # set_position_ned: position + yaw
    assert pos.pos_m == (1, 2, 3) and all(math.isnan(v) for v in pos.vel_m_s)
    both = decode_setpoint(sp_msg(0x09C0))  # set_position_velocity_ned
    assert both.pos_m == (1, 2, 3) and both.vel_m_s == (4, 5, 6)
    body = decode_setpoint(sp_msg(0x05C7, mavlink.MAV_FRAME_BODY_NED))  # set_velocity_body: yaw rate
    assert body.frame is SetpointFrame.BODY_NED and body.yaw_rate_rad_s == 0.25 and math.isnan(body.yaw_rad)
    assert decode_setpoint(sp_msg(0x09C7, mavlink.MAV_FRAME_GLOBAL)) is None


def test_int_params_travel_bytewise_as_px4_advertises():
    wire = param_to_wire(10040, ParamType.INT32)
    assert wire != 10040.0 and param_from_wire(wire, ParamType.INT32) == 10040
    assert param_to_wire(2.5, ParamType.REAL32) == 2.5


def test_acks_go_to_the_sender_with_px4_results():
    w, ep = endpoint()
    w.run_for(1.0)
    [ack] = send(ep, w, cmd(400, 1))
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (400, 1, 245, 190)
    w.run_for(3.0)
    [ack] = send(ep, w, cmd(400, 1))
    assert ack.result == 0 and w.uav.armed
    [ack] = send(ep, w, cmd(511, 0, 100000))
    assert ack.result == mavlink.MAV_RESULT_FAILED  # the heartbeat rate is fixed
    [ack] = send(ep, w, cmd(511, 245, 1000000))
    assert ack.result == 0 and ep.streams["EXTENDED_SYS_STATE"].interval_s == 1.0
    [ack] = send(ep, w, cmd(31337))
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_request_message_sends_autopilot_version_and_home():
    w, ep = endpoint()
    ack, version = send(ep, w, cmd(512, 148))
    assert ack.result == 0 and version.get_type() == "AUTOPILOT_VERSION"
    assert version.capabilities == 59647 and version.flight_sw_version == 255
    ack, home = send(ep, w, cmd(512, 242))
    assert home.get_type() == "HOME_POSITION"
    assert home.latitude == pytest.approx(473977420, abs=2) and home.longitude == pytest.approx(
        85455940, abs=2
    )


def test_parameters_read_set_and_list():
    w, ep = endpoint()
    [pv] = send(ep, w, GCS.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert pv.param_value == 2.5 and pv.param_type == 9
    [pv] = send(ep, w, GCS.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 7.0, 9))
    assert pv.param_value == 7.0 and w.uav.params["MIS_TAKEOFF_ALT"] == 7.0
    wire = param_to_wire(3, ParamType.INT32)
    [pv] = send(ep, w, GCS.param_set_encode(1, 1, b"COM_OBL_RC_ACT", wire, 6))
    assert w.uav.params["COM_OBL_RC_ACT"] == 3
    values = send(ep, w, GCS.param_request_list_encode(1, 1))
    assert len(values) == len(w.uav.params.names()) == values[0].param_count
    assert send(ep, w, GCS.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1)) == []


def test_streams_come_at_px4_rates():
    w, ep = endpoint()
    counts = {}
    for _ in range(1000):  # 10 s at the control rate
        w.run_for(0.01)
        for m in decode(ep.due(w.time_s)):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    for name, hz in (
        ("ATTITUDE", 100),
        ("LOCAL_POSITION_NED", 30),
        ("GLOBAL_POSITION_INT", 50),
        ("SYS_STATUS", 5),
    ):
        assert counts[name] == pytest.approx(10 * hz, rel=0.05), name
    assert 10 <= counts["HEARTBEAT"] <= 12  # 1 Hz, plus one at once on each status change


def test_statustext_ends_with_tab_and_long_texts_come_in_chunks():
    w, ep = endpoint()
    w.run_for(1.0)
    send(ep, w, cmd(400, 1))
    texts = [m for m in decode(ep.due(w.time_s)) if m.get_type() == "STATUSTEXT"]
    assert [t.chunk_seq for t in texts] == [0, 1] and texts[0].id == texts[1].id != 0
    assert texts[0].text + texts[1].text == "Arming denied: Resolve system health failures first\t"
    assert texts[0].severity == 2


def test_garbage_is_ignored_and_counted():
    w, ep = endpoint()
    rng = random.Random(7)
    good = cmd(400, 1).pack(GCS)
    crc_broken = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    junk = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(2000)]
    junk += [crc_broken, b"\xfd", b"\xfe\x09", b"", good[:10]]
    junk.append(GCS.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(GCS))  # another system
    junk.append(GCS.command_long_encode(1, 100, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(GCS))  # a camera
    w.run_for(5.0)
    for data in junk:
        assert ep.receive(data, w.time_s, 0.0) == []
    c = ep.stats.counters
    assert c["datagrams"] == len(junk)
    assert c["wrong_target"] == 2
    assert c["bad_data"] + c["undecodable"] + c["unknown_message"] >= 1900
    assert not w.uav.armed  # nothing in the garbage armed it
    [ack] = send(ep, w, cmd(400, 1))  # and the next good command still works
    assert ack.result == 0 and w.uav.armed


def test_a_link_loss_fault_silences_the_vehicle_for_its_duration():
    w = world(faults=[{"type": "link_loss", "target": "uav", "when": {"at_s": 2.0}, "duration_s": 3.0}])
    enc = TelemetryEncoder(w.uav, 1, MAV_TYPE_QUADROTOR, w.home, w.uav.origin_ned_m, 0.0)
    ep = VehicleEndpoint(enc, DEFAULT_RATES_HZ, silent=lambda t: bool(w.faults.active("link_loss", t, "uav")))
    silent = []
    for _ in range(800):
        w.run_for(0.01)
        if not ep.due(w.time_s):
            silent.append(w.time_s)
    assert silent[0] == pytest.approx(2.0, abs=0.011) and silent[-1] == pytest.approx(4.99, abs=0.011)
    assert len(silent) == pytest.approx(300, abs=2)  # nothing at all for 3 s, then the streams resume


def test_home_moves_to_where_the_vehicle_arms_while_the_origin_stays_where_it_booted():
    """As PX4: HOME_POSITION (global, and x/y/z in the local frame) is set on arming;
    GPS_GLOBAL_ORIGIN, the local frame's origin, does not move."""
    w, ep = endpoint()
    ack, origin = send(ep, w, cmd(512, 49))
    assert ack.result == 0 and origin.get_type() == "GPS_GLOBAL_ORIGIN"
    w.run_for(w.uav.ready_after_s + 0.1)
    w.uav_body.truth.pos_ned_m[:2] = (8.0, 3.0)  # carried there since it booted
    w.run_for(0.1)
    assert w.uav.arm().name == "ACCEPTED"
    _, home = send(ep, w, cmd(512, 242))
    assert (home.x, home.y) == pytest.approx((8.0, 3.0), abs=0.01)
    _, origin_now = send(ep, w, cmd(512, 49))
    assert (origin_now.latitude, origin_now.longitude) == (origin.latitude, origin.longitude)
    north_m = (home.latitude - origin.latitude) * 1e-7 * math.pi / 180 * 6371000
    assert north_m == pytest.approx(8.0, abs=0.02)  # the global home is the local one, projected


def test_the_origin_is_sent_once_by_itself_after_boot_as_px4_does():
    w, ep = endpoint()
    seen = []
    for _ in range(300):  # 3 s
        w.run_for(0.01)
        seen += [(w.time_s, m) for m in decode(ep.due(w.time_s)) if m.get_type() == "GPS_GLOBAL_ORIGIN"]
    assert len(seen) == 1 and seen[0][0] == pytest.approx(1.14, abs=0.011)  # PX4 SITL: 1.13-1.14 s (facts.md)
    _, asked = send(ep, w, cmd(512, 49))
    assert (asked.latitude, asked.longitude) == (seen[0][1].latitude, seen[0][1].longitude)


def test_ground_station_heartbeats_and_joysticks_reach_the_failsafes():
    """A GCS-type HEARTBEAT arms the data-link-loss check, a vehicle's does not; a MANUAL_CONTROL
    for this system is a joystick whose loss PX4 acts on, one for another system is not."""
    for hb_type, fails in ((mavlink.MAV_TYPE_QUADROTOR, False), (mavlink.MAV_TYPE_GCS, True)):
        w, ep = endpoint(airborne(world(uav={"params": {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5}}), 5.0))
        send(ep, w, GCS.heartbeat_encode(hb_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        w.run_for(6.0)  # then silence
        assert (w.uav.failsafe is not None) is fails, hb_type
    for target, fails in ((7, False), (1, True)):
        w, ep = endpoint(world())
        w.run_for(4.0)
        send(ep, w, GCS.manual_control_encode(target, 0, 0, 500, 0, 0))
        w.uav.arm()
        w.uav.takeoff()
        for _ in range(60):  # the joystick for 6 s, then none
            send(ep, w, GCS.manual_control_encode(target, 0, 0, 500, 0, 0))
            w.run_for(0.1)
        w.run_for(1.0)
        assert (w.uav.nav_mode is FlightMode.RTL) is fails, target
