"""A real PX4 lands on the simulated UGV: PX4 SITL (SIH) flies `missions/land.yaml`, the simulator
serves the UGV (a pad at ground level, SIH's ground) and the camera from PX4's own ground truth,
and judges the touchdown from that truth (external-UAV mode).

The pad at 0, 0.4 (the paper's scenario) and 1 m/s, each landing within 0.15 m of the marker's
centre; scripts/bench_px4_external.py measures more runs (docs/benchmarks.md has its figures). PX4 starts
on an instance from 2 (its system id is not the UGV's 2),
the simulator on free ports. `fly` runs at normal priority: PX4 SITL shares the machine's two
cores, and the app at real-time priority starves SIH's sensors. Even so PX4 SITL itself sometimes
fails safe on this machine (its log says "Failsafe activated"); such a run is flown once more, on a
fresh PX4, and said. A run where PX4 did not fail safe counts as it is."""

from __future__ import annotations

import asyncio
import warnings
from pathlib import Path

import pytest
import yaml
from px4_sitl import px4_sitl
from test_fly_realtime import MISSIONS, Flight

from offboard_lander.sim_process import SimProcess, free_udp_port

pytestmark = pytest.mark.realtime

WORLD = Path(__file__).parents[1] / "sim_autopilot" / "worlds" / "px4_sitl.yaml"
# from the marker's centre (the pad's half-width: 0.335 m). scripts/bench_px4_external.py, 12 runs
# at 0 / 0.4 / 1 m/s: 0.001-0.098 m (docs/benchmarks.md). PX4 SITL's EKF (its velocity off by
# 0.15-0.34 m/s rms) drifts the UAV in the last half metre, where the tag is seen least
MAX_ERROR_M = 0.15


def pad_world(tmp_path: Path, speed_m_s: float) -> Path:
    data = yaml.safe_load(WORLD.read_text())
    data["ugv"]["motion"]["segments"] = [{"type": "constant", "speed_m_s": speed_m_s, "duration_s": 3600}]
    path = tmp_path / f"pad_{speed_m_s}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


async def land_px4_on_the_pad(tmp_path: Path, speed_m_s: float) -> tuple[int, str, dict, bool]:
    """fly's exit code and output, the simulator's report, and whether PX4 itself failed safe."""
    async with px4_sitl(first_instance=2) as px4:
        extra = ["--external-uav", f"udpout:127.0.0.1:{px4.gcs_port}", "--external-uav-sysid", str(px4.sysid)]
        sim = SimProcess(free_udp_port(), free_udp_port(), world=pad_world(tmp_path, speed_m_s), extra=extra)
        async with sim:
            flight = Flight.of(
                "--mission", str(MISSIONS / "land.yaml"), "--connection", px4.url,
                "--system-id", str(px4.sysid), "--ugv", sim.ugv_url, "--camera", sim.camera_url,
                "--deck-height", "0", "--command-port", "0", "--normal-priority", "--set-params",
            )  # fmt: skip
            await flight.start()
            try:
                rc = await flight.finish(timeout_s=240)
            finally:
                if flight.proc.returncode is None:  # timed out: stopped, not left flying
                    flight.proc.kill()
                    await flight.proc.wait()
            await asyncio.sleep(1.0)  # the truth of the last touchdown reaches the report
            await sim.stop()
        return rc, flight.output, sim.report, px4.failed_safe(flight.output)


async def _lands_on_the_moving_pad(tmp_path: Path, speed_m_s: float) -> None:
    rc, output, report, failed_safe = await land_px4_on_the_pad(tmp_path, speed_m_s)
    if rc != 0 and failed_safe:
        warnings.warn("PX4 SITL failed safe by itself: flying once more on a fresh PX4", stacklevel=1)
        rc, output, report, failed_safe = await land_px4_on_the_pad(tmp_path, speed_m_s)
    if rc != 0 or "mission completed" not in output:
        pytest.fail(f"{speed_m_s} m/s: fly exit {rc} (PX4 failed safe by itself: {failed_safe}):\n"
                    f"{output[-3000:]}")  # fmt: skip
    touchdowns = report["uav"]["touchdowns"]  # the truth, from PX4's ground truth
    assert touchdowns, (speed_m_s, report["uav"])
    first = touchdowns[0]  # the landing: the first time PX4's truth comes down after lift-off
    assert first["on_ugv_deck"] and first["marker_distance_m"] <= MAX_ERROR_M, (speed_m_s, first)
    assert report["ugv"]["distance_driven_m"] >= speed_m_s * 20, report["ugv"]  # on a moving pad


@pytest.mark.timeout(600)  # a flight bounded at 240 s, flown once more if PX4 failed safe by itself
@pytest.mark.parametrize("speed_m_s", [0.0, 0.4, 1.0])
async def test_px4_sitl_lands_on_the_pad(tmp_path, speed_m_s):
    await _lands_on_the_moving_pad(tmp_path, speed_m_s)
