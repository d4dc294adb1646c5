"""The pilot always wins, over real MAVLink: a ground station switching the UAV to Hold during a
`fly` ends the run within a second, with its own exit code, and the app sends that vehicle nothing
more; on `offboard-lander sim` (its GCS link) and on real PX4 SITL (its GCS port).

The simulator's report is the truth for what reached the vehicle (its command log and the time of
its last setpoint); on PX4 the test watches PX4's own heartbeats and landed state afterwards."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest
from mav_client import MavClient
from px4_sitl import px4_sitl
from pymavlink.dialects.v20 import common as mavlink
from test_fly_realtime import MISSIONS, Flight

from offboard_lander.cli import EXIT_TAKEN_OVER
from offboard_lander.sim_process import SimProcess, free_udp_port

pytestmark = [pytest.mark.realtime, pytest.mark.slots(1)]  # no camera (tests/machine_share.py)

GCS_SYSID = 255  # MavClient's
PX4_AUTO, PX4_LOITER = 4, 3  # custom main mode AUTO, sub mode LOITER (Hold)
SETTLE_S = 4.0  # into the goto: past MAVSDK's own 3 s of setpoints after offboard start


def set_hold(gcs: MavClient, target: int) -> float:
    """A ground station's DO_SET_MODE to Hold (PX4's custom mode, as QGroundControl sends it)."""
    gcs.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_LOITER,
        target=target,
    )  # fmt: skip
    return time.monotonic()


async def take_over_during_goto(flight: Flight, gcs: MavClient, target: int) -> tuple[int, float]:
    """Start ``flight``, switch the UAV to Hold from the GCS once its first goto is under way; the
    exit code and the seconds from the mode change to the app's line that says it was taken over."""
    await flight.start()
    await flight.wait_for("uav: goto", timeout_s=90)
    await asyncio.sleep(SETTLE_S)
    sent = set_hold(gcs, target)
    await flight.wait_for("mission taken over", timeout_s=10)
    said = time.monotonic()
    rc = await flight.finish(timeout_s=15)
    return rc, said - sent


async def test_a_gcs_hold_on_the_simulator_ends_the_run_and_nothing_more_is_sent():
    gcs_port = free_udp_port()
    async with SimProcess(free_udp_port(), free_udp_port(), extra=["--gcs-port", str(gcs_port)]) as sim:
        async with MavClient(gcs_port) as gcs:
            await gcs.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout_s=10)
            flight = Flight(sim, MISSIONS / "takeoff_land.yaml")
            rc, reaction_s = await take_over_during_goto(flight, gcs, target=1)
        await sim.stop()
    out = flight.output
    assert rc == EXIT_TAKEN_OVER and "uav taken over" in out and "to HOLD" in out, out
    assert reaction_s < 1.0, reaction_s
    link = sim.report["links"]["uav"]
    t_gcs = next(
        t for t, what, sysid in link["commands"] if sysid == GCS_SYSID and what == "MAV_CMD_DO_SET_MODE"
    )
    after = [(t, what) for t, what, sysid in link["commands"] if t >= t_gcs and sysid != GCS_SYSID]
    assert after == [], after  # no offboard stop, no hold, no land over the pilot
    assert link["last_setpoint_s"] < t_gcs + 0.05  # the setpoints stopped with the takeover
    assert sim.report["uav"]["final_mode"] == "AUTO.LOITER" and sim.report["uav"]["final_armed"]


async def test_on_px4_sitl_a_gcs_hold_ends_the_run_and_px4_keeps_the_pilots_mode(tmp_path: Path):
    async with px4_sitl() as px4:
        mission = tmp_path / "takeoff_land.yaml"  # PX4 instance N is system N+1
        text = (MISSIONS / "takeoff_land.yaml").read_text()
        mission.write_text(text.replace("system_id: 1", f"system_id: {px4.sysid}"))
        async with MavClient(peer=("127.0.0.1", px4.gcs_port)) as gcs:
            flight = Flight.of("--mission", str(mission), "--connection", px4.url, "--command-port", "0")
            rc, reaction_s = await take_over_during_goto(flight, gcs, target=px4.sysid)
            exited = time.monotonic()
            await asyncio.sleep(3.0)  # what PX4 does after the app has gone: the pilot's Hold, flying
            beats = [
                m for t, m in gcs.received
                if t > exited and m.get_type() == "HEARTBEAT" and m.get_srcSystem() == px4.sysid
            ]  # fmt: skip
            states = [
                m.landed_state for t, m in gcs.received
                if t > exited and m.get_type() == "EXTENDED_SYS_STATE" and m.get_srcSystem() == px4.sysid
            ]  # fmt: skip
    out = flight.output
    assert rc == EXIT_TAKEN_OVER and "uav taken over" in out and "to HOLD" in out, out
    assert reaction_s < 1.0, reaction_s
    assert beats and all((m.custom_mode >> 16) & 0xFF == PX4_AUTO and m.custom_mode >> 24 == PX4_LOITER
                         for m in beats), [hex(m.custom_mode) for m in beats]  # fmt: skip
    assert states and all(s == mavlink.MAV_LANDED_STATE_IN_AIR for s in states), states


async def test_on_px4_sitl_takeoff_land_completes_without_a_false_takeover(tmp_path: Path):
    """PX4 switches modes by itself around a landing (to the user's mode on disarm, shown at once on
    CURRENT_MODE while the disarm waits for the next heartbeat): none of it is a takeover."""
    async with px4_sitl() as px4:
        mission = tmp_path / "takeoff_land_completes.yaml"
        text = (MISSIONS / "takeoff_land.yaml").read_text()
        mission.write_text(text.replace("system_id: 1", f"system_id: {px4.sysid}"))
        flight = Flight.of("--mission", str(mission), "--connection", px4.url, "--command-port", "0")
        await flight.start()
        rc = await flight.finish(timeout_s=180)
    assert rc == 0 and "mission completed" in flight.output, flight.output
    assert "taken over" not in flight.output
