"""External-UAV mode without PX4: the ground truth's arithmetic, and the world built on it (the
camera sees the pad's marker from the truth; touchdowns and lift-offs are told from it)."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sim_helpers import run_cli

from sim_autopilot.errors import SimError
from sim_autopilot.external_uav import (
    BootClock,
    ExternalUav,
    GroundTruthLink,
    TruthSample,
    parse_external_url,
    quat_to_matrix,
)
from sim_autopilot.geo import GeoPoint, ned_to_geo
from sim_autopilot.rotation import euler_to_matrix, matrix_to_quaternion
from sim_autopilot.world import World
from sim_autopilot.world_file import load_world

ROOT = Path(__file__).parents[1]
HOME = GeoPoint(47.397742, 8.545594, 489.4)


def test_the_external_url_is_pxs_gcs_link_and_anything_else_is_named():
    assert parse_external_url("udpout:127.0.0.1:18572") == ("127.0.0.1", 18572)
    for bad in ("udpin://0.0.0.0:14540", "udpout:127.0.0.1", "udpout:127.0.0.1:0", "127.0.0.1:18570", ""):
        with pytest.raises(SimError, match="udpout:HOST:PORT"):
            parse_external_url(bad)


def test_quaternions_give_back_the_rotation_they_came_from():
    rng = np.random.default_rng(3)
    for _ in range(50):
        r = euler_to_matrix(*rng.uniform(-math.pi, math.pi, 3))
        assert np.allclose(quat_to_matrix(*matrix_to_quaternion(r)), r, atol=1e-9)
        w, x, y, z = matrix_to_quaternion(r)
        assert np.allclose(quat_to_matrix(-w, -x, -y, -z), r, atol=1e-9)  # PX4 sends either sign


class FakeLink:
    """What ExternalUav reads of a GroundTruthLink: samples on the host clock, PX4's boot offset."""

    def __init__(self):
        self.samples: list[TruthSample] = []
        self.boot_clock = BootClock()
        for k in range(10):  # host monotonic = PX4 boot time + 100 s
            self.boot_clock.add(k * 0.1, k * 0.1 - 100.0)
        self.armed = True
        self.custom_mode = 6 << 16  # OFFBOARD
        self.peer, self.sysid = ("127.0.0.1", 18572), 3

    def add(self, recv_s, ned, vel=(0.0, 0.0, 0.0), yaw_rad=0.0):
        g = ned_to_geo(HOME, *ned)
        q = matrix_to_quaternion(euler_to_matrix(0.0, 0.0, yaw_rad))
        self.samples.append(TruthSample(recv_s, g.lat_deg, g.lon_deg, g.alt_amsl_m, q, (0.0, 0.0, 0.0), vel))


def _uav(link, now):
    return ExternalUav(link, HOME, clock=lambda: now[0])


def test_the_truth_is_interpolated_to_now_and_dead_reckoned_briefly_past_the_newest_sample():
    link, now = FakeLink(), [0.0]
    link.add(10.00, (0.0, 0.0, -2.0), vel=(1.0, 0.0, 0.0))
    link.add(10.01, (0.01, 0.0, -2.0), vel=(1.0, 0.0, 0.0), yaw_rad=0.02)
    uav = _uav(link, now)
    now[0] = 10.005
    uav.control_step(0.0, 0.01)
    assert uav.truth.pos_ned_m == pytest.approx((0.005, 0.0, -2.0), abs=1e-4)
    assert math.atan2(uav.truth.rot[1, 0], uav.truth.rot[0, 0]) == pytest.approx(0.01, abs=1e-4)
    assert uav.truth_time_s == pytest.approx(10.005 - 100.0)  # on PX4's boot clock
    now[0] = 10.03  # 20 ms past the newest: dead-reckoned on its velocity
    uav.control_step(0.0, 0.01)
    assert uav.truth.pos_ned_m[0] == pytest.approx(0.03, abs=1e-4)
    now[0] = 11.0  # a stalled stream: no further than MAX_EXTRAPOLATE_S
    uav.control_step(0.0, 0.01)
    assert uav.truth.pos_ned_m[0] == pytest.approx(0.06, abs=1e-4)
    assert uav.armed and uav.nav_mode == "OFFBOARD"


@pytest.mark.parametrize("heading_deg", [0.0, 90.0])
def test_the_world_follows_an_external_uav_sees_the_pad_and_judges_its_touchdown(heading_deg):
    config = load_world(ROOT / "sim_autopilot" / "worlds" / "px4_sitl.yaml")
    start = config.ugv.start.model_copy(update={"heading_deg": heading_deg})
    config = config.model_copy(
        update={
            "home": config.home.model_copy(update={"alt_amsl_m": HOME.alt_amsl_m}),
            "ugv": config.ugv.model_copy(update={"start": start}),
            "camera": config.camera.model_copy(update={"misalignment_sigma_deg": 0.0}),  # straight down
        }
    )
    link, now = FakeLink(), [0.0]
    uav = _uav(link, now)
    world = World(config, uav)
    assert world.uav is uav and world.ugv.params["MAV_SYS_ID"] == 2

    def fly_to(ned, vel=(0.0, 0.0, 0.0), seconds=0.1):
        for _ in range(round(seconds * 100)):
            now[0] += 0.01
            link.add(now[0], ned, vel)
            world.run_for(0.01)

    fly_to((0.0, 0.0, 0.0), seconds=0.5)  # on the pad: no touchdown (it never left)
    assert not world.recorder.touchdowns and not world.recorder.liftoffs_s
    fly_to((0.0, 0.0, -3.0), seconds=0.5)
    assert len(world.recorder.liftoffs_s) == 1
    frame = world.camera.capture()
    assert frame.truth.marker_px is not None
    assert frame.capture_time_s == pytest.approx(now[0] - 100.0, abs=0.02)
    u, v = frame.truth.marker_px
    assert abs(u - 320) < 5 and abs(v - 240) < 5  # straight below
    patch = frame.image[int(v) - 20 : int(v) + 20, int(u) - 20 : int(u) + 20]
    assert patch.std() > 40  # the marker's black and white, not bare ground
    fly_to((0.0, 0.0, -3.0), seconds=3.0)  # 3 s after lift-off the pad starts north at 0.4 m/s
    assert world.ugv_body.speed_m_s > 0.3
    pad_n, pad_e, pad_v = world.ugv_body.north_m, world.ugv_body.east_m, world.ugv_body.vel_ned_m_s
    fly_to((pad_n + 0.1, pad_e + 0.05, 0.0), vel=(pad_v[0], pad_v[1], 0.3))  # down, just off its centre
    (td,) = world.recorder.touchdowns
    assert td.on_ugv_deck and td.surface == "ugv_deck"
    assert td.marker_distance_m == pytest.approx(math.hypot(0.1, 0.05), abs=0.02)
    ahead, right = (0.1, 0.05) if heading_deg == 0.0 else (0.05, -0.1)  # north of an eastbound pad: left
    assert td.marker_offset_fwd_right_m == pytest.approx((ahead, right), abs=0.02)
    assert td.rel_speed_m_s == pytest.approx(0.3, abs=0.1)  # the pad moves with it; the descent remains
    report = world.recorder.report()["uav"]
    assert report["final_armed"] and report["final_mode"] == "OFFBOARD"  # PX4's, as it said


def test_the_boot_clock_follows_a_drifting_px4_clock_through_delayed_samples():
    """PX4 SITL's clock runs ~2 % slow; samples arrive 0-30 ms late. The least-delayed line, not the
    least offset ever seen (2 s behind at 100 s)."""
    rng = np.random.default_rng(1)
    clock = BootClock()
    for k in range(5000):  # 100 s at 50 Hz
        boot = k * 0.02
        host = 500.0 + boot / 0.978 + rng.exponential(0.008)
        clock.add(host, boot)
    host_now = 500.0 + 100.0 / 0.978
    assert clock.boot_time_s(host_now) == pytest.approx(100.0, abs=0.003)


def test_yaw_90_deg_turns_the_body_x_axis_east():
    q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # +90 deg about down (NED z)
    assert np.allclose(quat_to_matrix(*q) @ (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), atol=1e-9)


class FakePx4(asyncio.DatagramProtocol):
    """PX4's GCS link as far as the link reads it: heartbeats, ATTITUDE and HIL_STATE_QUATERNION of
    ``sysid`` (and of ``other``, a second autopilot on the link) to whoever talked to it last."""

    def __init__(self, sysid: int, other: int | None = None, truth: bool = True):
        self.sysid, self.other, self.truth = sysid, other, truth
        self.peer = None

    def datagram_received(self, data, addr):
        self.peer = addr

    async def run(self, transport, seconds: float):
        mavs = {s: mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in (self.sysid, self.other) if s}
        boot = 0.0
        end = asyncio.get_running_loop().time() + seconds
        while asyncio.get_running_loop().time() < end:
            if self.peer is not None:
                for sysid, mav in mavs.items():
                    alt = 489_400 if sysid == self.sysid else 600_000  # the other one elsewhere
                    hb = mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_PX4, 157, 6 << 16, 4, 3)
                    msgs = [hb, mavlink.MAVLink_attitude_message(int(boot * 1000), 0, 0, 0, 0, 0, 0)]
                    if self.truth:
                        where = (473977420, 85455940, alt)
                        q = [1, 0, 0, 0]
                        msgs.append(
                            mavlink.MAVLink_hil_state_quaternion_message(0, q, 0, 0, 0, *where, *[0] * 8)
                        )
                    for m in msgs:
                        transport.sendto(m.pack(mav), self.peer)
            boot += 0.02
            await asyncio.sleep(0.02)


async def _fake(sysid, other=None, truth=True):
    loop = asyncio.get_running_loop()
    fake = FakePx4(sysid, other, truth)
    transport, _ = await loop.create_datagram_endpoint(lambda: fake, local_addr=("127.0.0.1", 0))
    task = asyncio.create_task(fake.run(transport, 5.0))
    return fake, transport, task, transport.get_extra_info("sockname")[1]


async def test_the_link_follows_the_px4_asked_for_and_names_one_that_sends_no_truth():
    _, transport, task, port = await _fake(sysid=3, other=5)
    try:
        link = GroundTruthLink("127.0.0.1", port, sysid=3)
        await link.open()
        first = await link.first_sample(5.0)
        assert link.sysid == 3 and first.alt_m == pytest.approx(489.4)  # not the other autopilot's
        assert link.armed and link.boot_clock.known
        await link.close()
    finally:
        task.cancel()
        transport.close()
    _, transport, task, port = await _fake(sysid=3, truth=False)  # not SIH: no ground truth
    try:
        link = GroundTruthLink("127.0.0.1", port)
        await link.open()
        with pytest.raises(SimError, match=r"no ground truth .* within 1 s"):
            await link.first_sample(1.0)
        await link.close()
    finally:
        task.cancel()
        transport.close()


def test_faults_on_the_uavs_px4_are_refused_with_an_external_uav_before_anything_connects(tmp_path):
    world = tmp_path / "w.yaml"
    world.write_text(
        "version: 1\nfaults:\n  - {type: battery_critical, when: {at_s: 5}}\n"
        "  - {type: link_loss, target: uav, when: {at_s: 5}, duration_s: 1}\n"
        "  - {type: camera_drop, when: {at_s: 5}, duration_s: 1}\n"
    )
    done = run_cli("sim", "--external-uav", "udpout:127.0.0.1:9", "--world", str(world), timeout_s=30)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "battery_critical, link_loss" in done.stderr and "camera_drop" not in done.stderr.split("(")[1]
