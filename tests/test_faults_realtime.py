"""Faults over real MAVLink in real time: `fly` against `offboard-lander sim` with a world's `faults:`.

One flight carries a fault of every family that clears (the camera, the marker, the UGV's GPS and
the UAV's EKF, the link, the UGV, the wind) and still ends on the deck; one meets PX4's battery
failsafe, which wins. The lost link low over the deck is in test_fly_realtime.py. Outcomes come
from the simulator's ground-truth report."""

from __future__ import annotations

import asyncio

import pytest
import yaml
from test_fly_realtime import MISSIONS, Flight

from offboard_lander.cli import EXIT_TAKEN_OVER
from offboard_lander.sim_process import SimProcess, free_udp_port

pytestmark = pytest.mark.realtime

CLEARING = [  # one of each family, each clearing within 2 s
    {"type": "camera_freeze", "when": {"below_height_m": 3.0}, "duration_s": 0.6},
    {"type": "occlusion", "when": {"below_height_m": 1.5}, "duration_s": 0.5, "fraction": 0.3},
    {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": -5.0, "east_m": 8.0},
    {"type": "gps_jump", "target": "ugv", "when": {"below_height_m": 5.0}, "north_m": 3.0, "duration_s": 4.0},
    {"type": "ekf_reset", "target": "uav", "when": {"below_height_m": 4.0}, "north_m": -0.4, "east_m": 0.3},
    {"type": "packet_loss", "target": "uav",
     "when": {"after_liftoff_s": 2}, "duration_s": 99, "fraction": 0.1},
    {"type": "ugv_turn", "when": {"below_height_m": 2.5}, "rate_deg_s": 8.0, "duration_s": 2.0},
    {"type": "gust", "when": {"below_height_m": 2.0}, "north_m_s": 1.5, "duration_s": 1.0},
]  # fmt: skip


async def _fly(tmp_path, name: str, faults: list[dict]) -> tuple[int, str, dict]:
    world = tmp_path / f"{name}.yaml"
    world.write_text(yaml.safe_dump({"version": 1, "faults": faults}))
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim:
        fly = await Flight(sim, MISSIONS / "land.yaml").start()
        rc = await fly.finish(timeout_s=150)
        await sim.stop()
    return rc, fly.output, sim.report


async def test_a_fault_of_every_family_at_once_still_ends_on_the_deck_and_a_critical_battery_wins(tmp_path):
    (rc, out, report), (b_rc, b_out, b_report) = await asyncio.gather(
        _fly(tmp_path, "clearing", CLEARING),
        _fly(tmp_path, "battery", [{"type": "battery_critical", "when": {"below_height_m": 3.0}}]),
    )
    assert all(f["fired_s"] is not None for f in report["faults"]), report["faults"]
    assert rc == 0 and report["uav"]["outcome"] == "landed_on_deck", (report["uav"], out[-2000:])
    assert report["uav"]["touchdowns"][-1]["marker_distance_m"] < 0.15
    # PX4's battery failsafe: Hold for COM_FAIL_ACT_T, then Return; the app stops at the Hold
    assert b_rc == EXIT_TAKEN_OVER and "taken over" in b_out, b_out[-2000:]
    assert "entering Hold for 5 seconds" in b_out
    assert b_report["uav"]["outcome"] in ("hovering", "landed_on_ground"), b_report["uav"]
