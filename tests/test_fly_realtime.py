"""`offboard-lander fly` and `demo` over real MAVLink against `offboard-lander sim`, in real time.

Each scenario runs the CLI in its own process against its own simulator on free ports; outcomes
come from the simulator's ground-truth report. One flight per test: the Makefile runs several tests
at once, each holding its share of the machine (tests/machine_share.py).
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from pathlib import Path

import pytest
import yaml
from wheel_install import Installed

from offboard_lander.actions.common import wait_state
from offboard_lander.cli import (
    EXIT_ABORTED,
    EXIT_BAD_INPUT,
    EXIT_BAD_MISSION,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_TAKEN_OVER,
)
from offboard_lander.clock import LoopClock
from offboard_lander.mission.commands import send_command
from offboard_lander.sim_process import SimProcess, free_tcp_port, free_udp_port
from offboard_lander.trial import APP_GONE_S
from offboard_lander.vehicle.mavsdk_vehicle import connect_vehicles

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).parents[1]
MISSIONS = ROOT / "missions"
WORLDS = ROOT / "sim_autopilot" / "worlds"
ARM = "command MAV_CMD_COMPONENT_ARM_DISARM"
LAND = "command MAV_CMD_NAV_LAND"


async def cli(*args: str, timeout_s: float = 150.0, installed: Installed | None = None,
              cwd: Path | None = None) -> tuple[int, str, str]:  # fmt: skip
    """`offboard-lander ARGS` from this checkout, or from the wheel ``installed``."""
    command = [str(installed.cli)] if installed else [sys.executable, "-m", "offboard_lander"]
    proc = await asyncio.create_subprocess_exec(
        *command, *args, cwd=cwd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    return proc.returncode, out.decode(), err.decode()


async def wait_disarmed(sim: SimProcess, timeout_s: float = 60.0) -> None:
    """Listen on the UAV's port (free again once fly has exited) until PX4 has landed and disarmed."""
    clock = LoopClock()
    async with connect_vehicles({"uav": (sim.uav_url, 1)}, clock) as v:
        await wait_state(v["uav"], clock, lambda s: not s.armed, timeout_s, "the UAV to land and disarm")


def outcome_of(stdout: str) -> dict:
    return json.loads(stdout[stdout.rindex("\n{") + 1 :])


async def demo(tmp: Path, name: str, *args: str, **how) -> tuple[int, dict, dict]:
    report = tmp / f"{name}.json"
    rc, out, err = await cli("demo", "--report", str(report), *args, **how)
    assert "Traceback" not in err, err
    return rc, outcome_of(out), json.loads(report.read_text())


class Flight:
    """A `fly` process against a running simulator, its output read line by line."""

    def __init__(self, sim: SimProcess, mission: Path, *extra: str):
        self.port = free_tcp_port()
        self.args = [
            "fly", "--mission", str(mission), "--connection", sim.uav_url, "--ugv", sim.ugv_url,
            "--camera", sim.camera_url, "--command-port", str(self.port), "--set-params", *extra,
        ]  # fmt: skip
        self.lines: list[str] = []
        self.proc: asyncio.subprocess.Process | None = None

    @classmethod
    def of(cls, *args: str) -> Flight:
        """A `fly` with these arguments (against any vehicle, PX4 SITL for one)."""
        flight = cls.__new__(cls)
        flight.port, flight.args, flight.lines, flight.proc = None, ["fly", *args], [], None
        return flight

    async def start(self) -> Flight:
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "offboard_lander", *self.args,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
        )  # fmt: skip
        return self

    async def wait_for(self, text: str, timeout_s: float = 90.0) -> str:
        try:
            async with asyncio.timeout(timeout_s):
                while True:
                    line = (await self.proc.stdout.readline()).decode()
                    if not line:
                        raise AssertionError(f"fly ended before {text!r}:\n" + "".join(self.lines))
                    self.lines.append(line)
                    if text in line:
                        return line
        except BaseException:  # timed out, or cancelled by a sibling flight's failure: no orphan
            await self._kill()
            raise

    async def finish(self, timeout_s: float = 120.0) -> int:
        try:
            async with asyncio.timeout(timeout_s):
                rest = await self.proc.stdout.read()
        except BaseException:
            await self._kill()
            raise
        self.lines.append(rest.decode())
        return await self.proc.wait()

    async def _kill(self) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.kill()
            await asyncio.wait_for(self.proc.wait(), 5.0)

    @property
    def output(self) -> str:
        return "".join(self.lines)


# -- landing on the moving UGV -----------------------------------------------------------------------
def _landed_on_the_deck(speed: str, rc: int, outcome: dict, report: dict) -> None:
    last = report["uav"]["touchdowns"][-1]  # the truth
    assert rc == 0 and outcome["mission"] == "completed", (speed, outcome)
    assert last["on_ugv_deck"] and last["marker_distance_m"] <= 0.15, (speed, last)
    assert report["uav"]["final_armed"] is False


@pytest.mark.install
@pytest.mark.slots(4)  # the wheel's build (a core) when it runs first, then a camera flight
@pytest.mark.timeout(600)  # the wheel's build and install (a session fixture) count here when it runs first
async def test_lands_on_the_moving_ugv_at_0_4_m_s_from_the_installed_wheel(tmp_path, installed_wheel):
    """The paper's 0.4 m/s as a user runs it: `offboard-lander demo` installed from the wheel, from
    an empty folder, the world by its shipped name. (A still deck over MAVLink:
    tests/test_px4_external.py, on real PX4.)"""
    empty = tmp_path / "empty"
    empty.mkdir()
    _landed_on_the_deck("0.4", *await demo(tmp_path, "v0.4", "--world", "ugv_0_4", installed=installed_wheel,
                                           cwd=empty))  # fmt: skip
    assert list(empty.iterdir()) == []


async def test_lands_on_the_moving_ugv_at_1_m_s(tmp_path):
    _landed_on_the_deck("1.0", *await demo(tmp_path, "v1.0", "--world", str(WORLDS / "ugv_1_0.yaml")))


# -- the other missions ------------------------------------------------------------------------------
@pytest.mark.slots(1)  # no camera
async def test_takeoff_land_completes(tmp_path):
    rc, plain, report = await demo(tmp_path, "plain", "--mission", str(MISSIONS / "takeoff_land.yaml"))
    assert rc == 0 and plain["mission"] == "completed", plain
    assert report["uav"]["trajectory"]["max_height_m"] > 6.0 and report["uav"]["final_armed"] is False


async def test_the_ugv_mission_drives_the_ugv_and_the_uav_lands_on_it(tmp_path):
    rc, driven, report = await demo(tmp_path, "driven", "--mission", str(MISSIONS / "drive_and_land.yaml"),
                                    "--world", str(WORLDS / "ugv_driven.yaml"))  # fmt: skip
    assert rc == 0 and driven["mission"] == "completed" and driven["landed on the UGV's deck"], driven
    assert report["ugv"]["distance_driven_m"] > 5.0  # the world's UGV has no script: the mission drove it


# -- bad input: nothing connects, nothing arms ---------------------------------------------------------
BAD_MISSIONS = {
    "syntax": "version: 1\nuav: [\n",
    "not a mapping": "- takeoff\n",
    "no version": "uav: {actions: [{action: takeoff, expected_s: 5}]}\n",
    "unknown action": "version: 1\nuav: {actions: [{action: loop, expected_s: 5}]}\n",
    "unknown robot": "version: 1\nboat: {actions: []}\n",
    "missing field": "version: 1\nuav: {actions: [{action: takeoff}]}\n",
    "wrong type": "version: 1\nuav: {actions: [{action: takeoff, altitude_m: high, expected_s: 5}]}\n",
    "out of range": "version: 1\nuav: {actions: [{action: takeoff, altitude_m: 900, expected_s: 5}]}\n",
    "unknown field": "version: 1\nuav: {actions: [{action: takeoff, expected_s: 5, speed: 3}]}\n",
    "land not last": "version: 1\nuav: {actions: [{action: takeoff, expected_s: 5}, "
    "{action: land_on_ugv, expected_s: 9}, {action: land, expected_s: 9}]}\n",
    "no takeoff": "version: 1\nuav: {actions: [{action: goto, north_m: 1, east_m: 1, altitude_m: 5, "
    "expected_s: 9}]}\n",
    "bad preset": "version: 1\nlanding: {preset: yolo}\nuav: {actions: [{action: takeoff, expected_s: 5}]}\n",
}


@pytest.mark.slots(5)  # alone: a dozen CLIs start at once
async def test_bad_missions_and_urls_stop_before_anything_connects_or_arms(tmp_path):
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        runs = []
        for name, text in BAD_MISSIONS.items():
            path = tmp_path / f"{name.replace(' ', '_')}.yaml"
            path.write_text(text)
            runs.append(cli("fly", "--mission", str(path), "--connection", sim.uav_url, timeout_s=60))
        bad_url = cli(
            "fly", "--mission", str(MISSIONS / "land.yaml"), "--connection", "udpin://nowhere", timeout_s=60
        )
        bad_camera = cli(
            "fly", "--mission", str(MISSIONS / "land.yaml"), "--connection", sim.uav_url,
            "--ugv", sim.ugv_url, "--camera", str(tmp_path / "no-such-camera.mp4"), timeout_s=60,
        )  # fmt: skip
        land = yaml.safe_load((MISSIONS / "land.yaml").read_text())
        land["uav"]["camera"].update(width_px=1280, height_px=720)  # the simulator's camera: 640x480
        wrong_size = tmp_path / "wrong_size.yaml"
        wrong_size.write_text(yaml.safe_dump(land))
        other_camera = cli(
            "fly", "--mission", str(wrong_size), "--connection", sim.uav_url, "--ugv", sim.ugv_url,
            "--camera", sim.camera_url, "--command-port", "0", timeout_s=60,
        )  # fmt: skip
        *results, refused = await asyncio.gather(*runs, bad_url, bad_camera, other_camera)
        await sim.stop()
    for name, (rc, _, err) in zip(BAD_MISSIONS, results, strict=False):
        assert rc == EXIT_BAD_MISSION and "error:" in err and "Traceback" not in err, (name, rc, err)
    for rc, _, err in results[len(BAD_MISSIONS) :]:
        assert rc == EXIT_BAD_INPUT and "Traceback" not in err, err
    assert "port" in results[-2][2] and "no-such-camera" in results[-1][2]
    rc, _, err = refused  # connected, then refused at the camera check: nothing armed
    assert rc == EXIT_FAILED and "delivers 640x480 frames, its calibration is for 1280x720" in err, err
    assert ARM not in sim.report["links"]["uav"]["counters"]  # the simulator saw no arm command
    assert sim.report["uav"]["liftoffs_s"] == []


# -- failures in flight ---------------------------------------------------------------------------------
async def test_online_abort_during_follow_holds_and_lands(tmp_path):
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        fly = await Flight(sim, short_land(tmp_path, "abort")).start()
        await fly.wait_for("-> follow")
        refused = await send_command(fly.port, {"command": "fly to the moon"})
        status = await send_command(fly.port, {"command": "status"})
        reply = await send_command(fly.port, {"command": "abort"})
        rc = await fly.finish()
        await sim.stop()
    assert refused["ok"] is False and "command" in refused["error"]
    assert status["ok"] and status["reply"].startswith("running")  # the refusal changed nothing
    assert reply["ok"] and "aborted" in reply["reply"]
    assert rc == EXIT_ABORTED and "mission aborted" in fly.output, fly.output
    counters = sim.report["links"]["uav"]["counters"]
    assert counters.get(LAND, 0) >= 1 and sim.report["uav"]["touchdowns"], counters
    assert "-> descend" not in fly.output  # it did not go on landing on the UGV


async def test_telemetry_loss_low_over_the_deck_fails_the_action_and_lands_aside(tmp_path):
    fault = {"type": "link_loss", "target": "uav", "when": {"below_height_m": 1.5}, "duration_s": 1.5}
    rc, output, report = await _fly_world(tmp_path, "loss", [fault])
    assert rc == EXIT_FAILED and "telemetry stale" in output, output
    assert "move aside of the UGV placed by the camera" in output, output
    assert report["uav"]["touchdowns"] and report["uav"]["final_armed"] is False
    assert report["links"]["uav"]["counters"].get(LAND, 0) >= 1
    assert report["uav"]["outcome"] == "landed_on_ground", report["uav"]  # clear of the UGV, never beside it


async def test_ctrl_c_during_descent_stops_offboard_and_lands(tmp_path):
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        fly = await Flight(sim, short_land(tmp_path, "ctrl_c")).start()
        await fly.wait_for("-> descend")
        fly.proc.send_signal(signal.SIGINT)
        rc = await fly.finish(timeout_s=30)
        await wait_disarmed(sim)  # PX4 (the simulator) lands on its own once commanded
        await sim.stop()
    assert rc == EXIT_INTERRUPTED and "interrupted" in fly.output, fly.output
    report = sim.report
    assert report["links"]["uav"]["counters"].get(LAND, 0) >= 1
    assert report["uav"]["final_mode"] != "OFFBOARD" and report["uav"]["touchdowns"]


# faults over MAVLink: a world's `faults:`, outcomes from the simulator's truth
# the faults that clear within 2 s, by family: the camera's and the marker's in one flight, the
# position's, the links', the UGV's (a turn, then a brake) and the wind's in another
CAMERA_AND_MARKER = [
    {"type": "camera_freeze", "when": {"below_height_m": 3.0}, "duration_s": 0.6},
    {"type": "camera_black", "when": {"below_height_m": 2.2}, "duration_s": 0.4},
    {"type": "occlusion", "when": {"below_height_m": 1.6}, "duration_s": 0.5, "fraction": 0.3},
    {"type": "camera_drop", "when": {"below_height_m": 1.0}, "duration_s": 0.4},
    {"type": "false_marker", "id": 16, "size_m": 0.4, "north_m": 5.0, "east_m": 2.0},  # beside the UGV's way
]
POSITION_LINK_UGV_WIND = [
    {"type": "gps_jump", "target": "ugv", "when": {"below_height_m": 5.0}, "north_m": 3.0, "duration_s": 4.0},
    {"type": "ekf_reset", "target": "uav", "when": {"below_height_m": 4.0}, "north_m": -0.4, "east_m": 0.3},
    {"type": "packet_loss", "target": "uav",
     "when": {"after_liftoff_s": 2}, "duration_s": 99, "fraction": 0.1},
    {"type": "link_loss", "target": "ugv", "when": {"below_height_m": 3.0}, "duration_s": 1.5},
    {"type": "ugv_turn", "when": {"below_height_m": 2.5}, "rate_deg_s": 8.0, "duration_s": 2.0},
    {"type": "gust", "when": {"below_height_m": 2.0}, "north_m_s": 1.5, "duration_s": 1.0},
    {"type": "ugv_brake", "when": {"below_height_m": 1.2}, "decel_m_s2": 2.0},
]  # fmt: skip


def short_land(tmp_path: Path, name: str) -> Path:
    """missions/land.yaml without its goto: the UAV takes off from the deck (the default world's
    start) and lands on the UGV, which drives off 3 s after the lift-off (20 s shorter a flight).
    A file per flight: flights run at once."""
    mission = tmp_path / f"short_land_{name}.yaml"
    text = (MISSIONS / "land.yaml").read_text()
    mission.write_text("".join(line for line in text.splitlines(True) if "{action: goto" not in line))
    return mission


async def _fly_world(tmp_path: Path, name: str, faults: list[dict]) -> tuple[int, str, dict]:
    """`fly` of the short landing in a world with these faults; the simulator's report once the app
    has been gone for APP_GONE_S (as lockstep judges: what PX4 does with what it was left)."""
    world = tmp_path / f"{name}.yaml"
    world.write_text(yaml.safe_dump({"version": 1, "faults": faults}))
    async with SimProcess(free_udp_port(), free_udp_port(), world=world) as sim:
        fly = await Flight(sim, short_land(tmp_path, name)).start()
        rc = await fly.finish(timeout_s=150)
        await asyncio.sleep(APP_GONE_S)
        await sim.stop()
    return rc, fly.output, sim.report


async def test_a_camera_and_a_false_marker_still_end_on_the_deck(tmp_path):
    """The camera frozen, black, the marker half covered, the stream dropped, one after the other in
    the descent, and a marker with the tag's id beside the UGV's way, in view (the truth's count)."""
    rc, out, report = await _fly_world(tmp_path, "camera", CAMERA_AND_MARKER)
    assert all(f["fired_s"] is not None for f in report["faults"]), (rc, report["faults"], out[-2000:])
    assert report["faults"][-1]["in_view_frames"] > 10, report["faults"][-1]
    assert rc == 0 and report["uav"]["outcome"] == "landed_on_deck", (report["uav"], out[-2000:])
    assert report["uav"]["touchdowns"][-1]["marker_distance_m"] < 0.15


async def test_gps_ekf_links_ugv_and_wind_faults_still_end_on_the_deck(tmp_path):
    """With 10 % of the UAV's packets lost, the heartbeat that shows PX4's disarm after the landing
    may be lost too: PX4's own mode change on disarm is no takeover (vehicle/authority.py)."""
    rc, out, report = await _fly_world(tmp_path, "position", POSITION_LINK_UGV_WIND)
    assert all(f["fired_s"] is not None for f in report["faults"]), (rc, report["faults"], out[-2000:])
    assert rc == 0 and report["uav"]["outcome"] == "landed_on_deck", (report["uav"], out[-2000:])
    assert report["uav"]["touchdowns"][-1]["marker_distance_m"] < 0.15


async def test_a_critical_battery_hands_the_uav_to_px4s_failsafe(tmp_path):
    """PX4's battery failsafe: Hold for COM_FAIL_ACT_T, then Return; the app stops at the Hold."""
    rc, out, report = await _fly_world(
        tmp_path, "battery", [{"type": "battery_critical", "when": {"below_height_m": 3.0}}]
    )
    assert rc == EXIT_TAKEN_OVER and "taken over" in out and "entering Hold for 5 seconds" in out, out[-2000:]
    assert report["uav"]["outcome"] in ("hovering", "landed_on_ground"), report["uav"]


async def test_a_link_lost_both_ways_just_over_the_deck_leaves_px4s_failsafe_alone(tmp_path):
    """Nothing arrives either way for 2 s at 0.3 m. The emergency's first setpoint climbs off the deck
    with its velocity; PX4's offboard-loss failsafe flies Hold (COM_OBL_RC_ACT 5, set by --set-params)
    till setpoints arrive again. When the link is back, either the app sees that failsafe first
    (CURRENT_MODE: HOLD, intending OFFBOARD) and sends nothing more, or MAVSDK's re-sent climb has
    ended it first and the emergency goes on from above the deck: never a Land over PX4's failsafe,
    never unsafe."""
    fault = {"type": "link_loss", "target": "uav", "when": {"below_height_m": 0.3}, "duration_s": 2.0,
             "both_ways": True}  # fmt: skip
    rc, out, report = await _fly_world(tmp_path, "both_ways", [fault])
    assert "uav climb" in out and "off the deck" in out, out[-2000:]
    if rc == EXIT_TAKEN_OVER:
        # PX4's Hold is seen as a takeover; whether as its failsafe's too depends on which of its
        # messages gets through first once the link is back (STATUSTEXT, CURRENT_MODE): either way
        assert "uav taken over: it went from OFFBOARD to HOLD" in out, out[-2000:]
        assert report["uav"]["outcome"] in ("landed_on_deck", "hovering"), report["uav"]
        assert report["links"]["uav"]["counters"].get(LAND, 0) == 0  # no Land over PX4's failsafe
    else:
        assert rc == EXIT_FAILED and "telemetry stale" in out, out[-2000:]
        assert report["uav"]["outcome"] in ("landed_on_ground", "landed_on_deck"), report["uav"]


async def test_a_pilots_hold_in_the_descent_wins_and_nothing_more_is_sent(tmp_path):
    fault = {"type": "pilot_takeover", "when": {"below_height_m": 2.0}, "mode": "AUTO.LOITER"}
    rc, out, report = await _fly_world(tmp_path, "pilot", [fault])
    fired_s, link = report["faults"][0]["fired_s"], report["links"]["uav"]
    assert rc == EXIT_TAKEN_OVER and "uav taken over" in out, out[-2000:]
    assert fired_s is not None and link["last_setpoint_s"] < fired_s + 0.1  # the stream stopped with it
    assert [c for c in link["commands"] if c[0] > fired_s] == [], link["commands"]  # nothing sent after
    assert report["uav"]["final_mode"] == "AUTO.LOITER" and report["uav"]["outcome"] == "hovering"
