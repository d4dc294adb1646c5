"""Helpers for lockstep tests of the simulator: build a world, step it, watch what PX4 says."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

from sim_autopilot.modes import FlightMode
from sim_autopilot.setpoints import OffboardSetpoint, SetpointFrame
from sim_autopilot.world import World
from sim_autopilot.world_file import parse_world


def world(**overrides) -> World:
    """A world off the UGV, no wind, no estimator error unless asked: deterministic PX4 behaviour."""
    data = {
        "uav": {"start": {"on_ugv": False}, "estimator_error": {"enabled": False}},
        "ugv": {"motion": None, "start": {"north_m": 30.0}},
        "wind": {"gust_sigma_m_s": 0.0},
    }
    for key, value in overrides.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value  # lists replace
    return World(parse_world(data))


def texts(w: World) -> list[str]:
    """Drain the UAV's STATUSTEXT outbox."""
    out = [s.text for s in w.uav.outbox]
    w.uav.outbox.clear()
    return out


def run_until(w: World, cond, timeout_s: float, what: str) -> float:
    """Step until cond() holds; return the simulation time. Fails the test after timeout_s."""
    end = w.time_s + timeout_s
    while w.time_s < end:
        w.step()
        if w.tick % w.control_divider == 0 and cond():
            return w.time_s
    raise AssertionError(f"not reached within {timeout_s} s: {what}")


def airborne(w: World, altitude_m: float = 5.0) -> World:
    """Arm, take off to ``altitude_m`` and settle in Hold."""
    w.run_for(max(0.0, w.uav.ready_after_s - w.time_s) + 0.1)
    w.uav.params.set("MIS_TAKEOFF_ALT", altitude_m)
    assert w.uav.arm().name == "ACCEPTED"
    assert w.uav.takeoff().name == "ACCEPTED"
    run_until(w, lambda: w.uav.nav_mode is FlightMode.HOLD and not w.uav.landed, 30, "takeoff complete")
    w.run_for(5.0)
    return w


def stream(w: World, seconds: float, vel=(0.0, 0.0, 0.0), every_s: float = 0.05) -> None:
    """Send offboard velocity setpoints (LOCAL_NED) at 1/every_s Hz for ``seconds``."""
    n = max(1, round(seconds / every_s))
    for _ in range(n):
        w.uav.offboard_setpoint(OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=vel, yaw_rad=0.0))
        w.run_for(every_s)


def height_m(w: World) -> float:
    """Truth: the UAV's height above the ground."""
    return -float(w.uav_body.truth.pos_ned_m[2])


def speed_down_m_s(w: World) -> float:
    return float(w.uav_body.truth.vel_ned_m_s[2])


def isclose(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol


def load_script(name: str):
    """scripts/NAME.py as a module (its functions and tables, its main not run)."""
    path = Path(__file__).parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``offboard-lander ARGS`` in a child process, as a user would."""
    cmd = [sys.executable, "-m", "offboard_lander", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
