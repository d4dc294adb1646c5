"""The px4_precland strategy over MAVLink, in real time: `fly` against `offboard-lander sim` (its PX4
emulation: sim_autopilot/precland.py) and against real PX4 SITL (SIH) in external-UAV mode, whose
own precision landing (src/modules/navigator/precland.cpp) lands. The simulator's truth judges."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import yaml
from px4_sitl import px4_sitl
from sim_helpers import load_script
from test_fly_realtime import Flight
from test_px4_external import pad_world

from offboard_lander.sim_process import SimProcess, free_udp_port

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).parents[1]
compare = load_script("compare_px4_precland")
HANDED_OVER = "PX4's precision landing took the descent"


def precland_mission(tmp_path: Path, deck_height_m: float) -> Path:
    data = compare.mission_data("px4_precland", 0.0)  # land.yaml, no goto, PX4's precision landing
    data["ugv"]["deck_height_m"] = deck_height_m
    path = tmp_path / "precland.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


async def test_px4_precland_over_mavlink_lands_on_the_still_ugv(tmp_path):
    world = ROOT / "sim_autopilot" / "worlds" / "ugv_0_0.yaml"
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim:
        fly = await Flight(sim, precland_mission(tmp_path, 0.39)).start()
        rc = await fly.finish(timeout_s=150)
        await asyncio.sleep(1.0)
        await sim.stop()
    out, report = fly.output, sim.report
    assert rc == 0 and "mission completed" in out and HANDED_OVER in out, out[-3000:]
    link = report["links"]["uav"]
    assert link["counters"].get("rx_LANDING_TARGET", 0) > 50, link["counters"]
    assert any(what == "MAV_CMD_DO_SET_MODE" for _, what, _ in link["commands"]), link["commands"]
    last = report["uav"]["touchdowns"][-1]  # the truth
    assert last["on_ugv_deck"] and last["marker_distance_m"] < 0.3, last
    assert report["uav"]["final_armed"] is False


@pytest.mark.timeout(400)
async def test_px4_sitls_own_precision_landing_lands_by_the_still_pad_and_the_app_judges_it(tmp_path):
    """PX4's precision landing fed LANDING_TARGET in MAV_FRAME_LOCAL_NED lands by the marker (0.3-0.6 m
    off on this machine: PX4 SITL's EKF velocity error against its position loop, docs/precland.md),
    and the app's camera verdict on the touchdown agrees with PX4's ground truth."""
    async with px4_sitl(first_instance=2) as px4:
        extra = ["--external-uav", f"udpout:127.0.0.1:{px4.gcs_port}", "--external-uav-sysid", str(px4.sysid)]
        sim = SimProcess(free_udp_port(), free_udp_port(), world=pad_world(tmp_path, 0.0), extra=extra)
        async with sim:
            fly = Flight.of(
                "--mission", str(precland_mission(tmp_path, 0.0)), "--connection", px4.url,
                "--system-id", str(px4.sysid), "--ugv", sim.ugv_url, "--camera", sim.camera_url,
                "--command-port", "0", "--normal-priority", "--set-params",
            )  # fmt: skip
            await fly.start()
            try:
                rc = await fly.finish(timeout_s=240)
            finally:
                if fly.proc.returncode is None:
                    fly.proc.kill()
                    await fly.proc.wait()
            await asyncio.sleep(1.0)
            await sim.stop()
    out, report = fly.output, sim.report
    first = report["uav"]["touchdowns"][0]  # PX4's ground truth
    # PX4's own accuracy, not the app's: 0.06-1.07 m off on this machine (one CI run put it 1.07 m off)
    assert first["marker_distance_m"] < 1.5, (first, out[-3000:])
    if rc == 0:  # the app judged it on the deck
        assert "mission completed" in out and HANDED_OVER in out, out[-3000:]
        assert first["marker_distance_m"] < 0.5, first
    else:
        assert "PX4 touched down" in out and "off the deck" in out, out[-3000:]
        assert first["marker_distance_m"] > 0.2, first
