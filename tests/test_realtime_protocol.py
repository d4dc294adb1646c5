"""PX4's protocol behaviour over real UDP, with a plain pymavlink client (real time)."""

import asyncio
import json
import math
import random
import sys
import time

import pytest
from mav_client import MavClient, mavlink
from mavsdk_flight import DemoPlan, demo_flight
from sim_helpers import run_cli

from offboard_lander.sim_process import SimProcess, free_udp_port

pytestmark = [pytest.mark.realtime, pytest.mark.slots(1)]  # no camera (tests/machine_share.py)

HOLD, OFFBOARD, POSCTL, TAKEOFF = 50593792, 393216, 196608, 33816576
NAN = math.nan


async def wait_armable(c: MavClient):
    await c.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & 0x10000000, timeout_s=10)


async def test_offboard_refused_without_stream_accepted_with_it_then_loss_failsafe():
    async with SimProcess(free_udp_port(), free_udp_port()) as sim, MavClient(sim.uav_port) as c:
        await wait_armable(c)
        c.send(c.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 4.0, 9))
        c.command(400, 1)
        assert (await c.ack(400)).result == 0
        c.command(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
        assert (await c.ack(22)).result == 0
        await c.wait("HEARTBEAT", lambda m: m.custom_mode == TAKEOFF, timeout_s=3)
        await c.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD and m.base_mode == 157, timeout_s=20)

        t = time.monotonic()
        c.command(176, 1, 6)  # DO_SET_MODE OFFBOARD, no setpoints ever sent
        assert (await c.ack(176, since=t)).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        await c.wait("STATUSTEXT", lambda m: "Offboard is currently not available" in m.text, since=t)

        def setpoint():
            c.send(
                c.mav.set_position_target_local_ned_encode(
                    0, 1, 1, 1, 0x09C7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
                )
            )

        for _ in range(30):  # 20 Hz for 1.5 s
            setpoint()
            await asyncio.sleep(0.05)
        t = time.monotonic()
        c.command(176, 1, 6)
        assert (await c.ack(176, since=t)).result == 0
        hb = await c.wait("HEARTBEAT", lambda m: m.custom_mode == OFFBOARD, timeout_s=2, since=t)
        assert hb.base_mode == 145 and hb.system_status == 4
        for _ in range(20):
            setpoint()
            await asyncio.sleep(0.05)
        t_stop = time.monotonic()
        fs = await c.wait("STATUSTEXT", lambda m: m.text == "Failsafe activated\t", timeout_s=3, since=t_stop)
        t_fs = next(t for t, m in c.received if m is fs)
        assert 0.9 <= t_fs - t_stop <= 1.4  # COM_OF_LOSS_T = 1.0 s
        hb = await c.wait("HEARTBEAT", lambda m: m.custom_mode == POSCTL, timeout_s=2, since=t_stop)
        assert (hb.base_mode, hb.system_status) == (209, 5)  # as real PX4: armed POSCTL, CRITICAL
        await asyncio.sleep(2.0)
        lpn = await c.wait("LOCAL_POSITION_NED", since=time.monotonic())
        assert lpn.vz == pytest.approx(0.7, abs=0.15)  # descending at MPC_LAND_SPEED
        ess = await c.wait("EXTENDED_SYS_STATE", since=time.monotonic())
        assert ess.landed_state == 2  # IN_AIR: no LANDING state in this failsafe


async def test_arming_refused_when_not_armable(tmp_path):
    world = tmp_path / "unhealthy.yaml"
    world.write_text("uav: {healthy: false}\n")
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim, MavClient(sim.uav_port) as c:
        await asyncio.sleep(4.5)
        status = await c.wait("SYS_STATUS", since=time.monotonic())
        assert not status.onboard_control_sensors_health & 0x10000000  # PREARM_CHECK clear
        t = time.monotonic()
        c.command(400, 1)
        assert (await c.ack(400, since=t)).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        await c.wait("STATUSTEXT", lambda m: m.text.startswith("Arming denied"), since=t)
        hb = await c.wait("HEARTBEAT", since=time.monotonic(), timeout_s=2)
        assert not hb.base_mode & 128


async def test_ugv_is_a_rover_driven_by_offboard_velocity_setpoints(tmp_path):
    world = tmp_path / "driven.yaml"
    world.write_text(
        "ugv: {motion: null, gps: {sigma_m: 0.0, vel_sigma_m_s: 0.0, vel_noise_sigma_m_s: 0.0}}\n"
    )
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim, MavClient(sim.ugv_port) as c:
        hb = await c.wait("HEARTBEAT")
        assert hb.type == mavlink.MAV_TYPE_GROUND_ROVER and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert c.received[-1][1].get_srcSystem() == 2
        await wait_armable(c)
        c.command(400, 1, target=2)
        assert (await c.ack(400)).result == 0
        start = await c.wait("LOCAL_POSITION_NED", since=time.monotonic())

        def drive():  # 0.6 m/s towards the east
            c.send(
                c.mav.set_position_target_local_ned_encode(
                    0, 2, 1, 1, 0x09C7, 0, 0, 0, 0, 0.6, 0, 0, 0, 0, 0, 0
                )
            )

        for _ in range(10):
            drive()
            await asyncio.sleep(0.05)
        c.command(176, 1, 6, target=2)
        assert (await c.ack(176)).result == 0
        for _ in range(120):  # 6 s
            drive()
            await asyncio.sleep(0.05)
        end = await c.wait("LOCAL_POSITION_NED", since=time.monotonic())
        assert end.y - start.y == pytest.approx(0.6 * 6 - 1.0, abs=1.0)  # turn on the spot, ramp, drive
        assert abs(end.vy - 0.6) < 0.1
        await asyncio.sleep(2.0)  # the stream stops: failsafe, the rover stops
        stopped = await c.wait("LOCAL_POSITION_NED", since=time.monotonic())
        assert math.hypot(stopped.vx, stopped.vy) < 0.05


@pytest.mark.slots(4)  # the flood keeps a core busy
async def test_garbage_floods_do_not_stop_heartbeats_or_a_following_flight():
    rng = random.Random(1)
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        async with MavClient(sim.uav_port) as c:
            good = c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)
            kinds = [
                lambda: bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))),  # noise
                lambda: good[:-2] + bytes([good[-2] ^ 0x5A, good[-1]]),  # bad CRC
                lambda: (
                    b"\xfd\x04\x00\x00\x01\xff\xbe" + bytes([0x39, 0x30, 0x00]) + b"abcd\x00\x00"
                ),  # unknown id
                lambda: c.mav.command_long_encode(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
                    c.mav
                ),  # wrong target
            ]
            t0 = time.monotonic()
            sent = 0
            while time.monotonic() - t0 < 4.0:
                for _ in range(100):
                    c.send_raw(rng.choice(kinds)())
                    sent += 1
                await asyncio.sleep(0.005)
            t1 = time.monotonic()
            beats = c.count("HEARTBEAT", t0, t1)
            assert sent >= 10_000
            assert beats >= 3  # 1 Hz kept through 4 s of flood
            assert c.count("ATTITUDE", t0, t1) >= 250  # the 100 Hz stream kept flowing too
            hb = await c.wait("HEARTBEAT", since=time.monotonic(), timeout_s=2)
            assert not hb.base_mode & 128  # nothing in the flood armed it
        result = await asyncio.wait_for(demo_flight(sim.uav_url, None, DemoPlan(leg_duration_s=2.0)), 150)
        assert result.disarmed_after_land
        await sim.stop()
    assert sim.report["realtime"]["overruns"] == 0  # kept real time through the flood
    counters = sim.report["links"]["uav"]["counters"]
    assert counters["wrong_target"] >= 1000
    assert (
        counters.get("bad_data", 0) + counters.get("undecodable", 0) + counters.get("unknown_message", 0)
        > 5000
    )


def test_sim_runs_for_a_duration_and_writes_its_report(tmp_path):
    report = tmp_path / "r.json"
    args = [
        "--duration",
        "3",
        "--report",
        str(report),
        "--uav-port",
        str(free_udp_port()),
        "--ugv-port",
        str(free_udp_port()),
    ]
    proc = run_cli("sim", *args)
    assert proc.returncode == 0, proc.stderr
    assert "udpin://0.0.0.0:" in proc.stdout and "simulator ready" in proc.stdout
    data = json.loads(report.read_text())
    assert data["format"] == "offboard-lander/sim-report/1"
    assert data["sim_time_s"] == pytest.approx(3.0, abs=0.02)
    assert 2.9 <= data["realtime"]["wall_s"] <= 3.6


async def test_gcs_link_carries_both_vehicles():
    gcs = free_udp_port()
    async with (
        SimProcess(free_udp_port(), free_udp_port(), extra=["--gcs-port", str(gcs)]),
        MavClient(gcs) as c,
    ):
        await asyncio.sleep(2.5)
        beats = {m.get_srcSystem(): m.type for _, m in c.received if m.get_type() == "HEARTBEAT"}
        assert beats == {1: mavlink.MAV_TYPE_QUADROTOR, 2: mavlink.MAV_TYPE_GROUND_ROVER}


async def test_sigterm_stops_the_simulator_and_writes_its_report():
    sim = SimProcess(free_udp_port(), free_udp_port())
    await sim.start()
    await asyncio.sleep(1.0)
    sim.proc.terminate()
    async with asyncio.timeout(15):
        code = await sim.proc.wait()
    assert code == 0
    report = json.loads(sim.report_path.read_text())
    assert report["sim_time_s"] > 0.9
    await sim.stop()


async def test_setpoint_arrivals_are_stamped_by_the_kernel_and_match_the_send_times():
    sent = []
    async with (
        SimProcess(free_udp_port(), free_udp_port(), extra=["--record-setpoints"]) as sim,
        MavClient(sim.uav_port) as c,
    ):
        await c.wait("HEARTBEAT")  # the simulator knows where to answer
        for _ in range(20):
            sent.append(time.monotonic())
            c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x09C7, *[0] * 11))
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.2)
        await sim.stop()
    link = sim.report["links"]["uav"]
    assert link["setpoint_arrival_stamps"] == ("kernel" if sys.platform == "linux" else "loop")
    arrived, read = link["setpoint_rx_monotonic_s"], link["setpoint_read_monotonic_s"]
    assert len(arrived) == len(read) == 20
    for t_sent, t_arrived, t_read in zip(sent, arrived, read, strict=True):
        assert t_sent - 0.001 <= t_arrived <= t_read + 1e-6  # the same clock as the sender's
        assert t_arrived - t_sent < 0.05
