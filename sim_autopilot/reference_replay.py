"""Replay a real PX4 reference flight's setpoints into the simulator, in lockstep, and measure both.

The simulated vehicle is PX4's SIH airframe (``sih-quadx``), hovering at 7 m in offboard, with
estimator error and wind off (the reference's EKF errors are not reproducible:
tests/data/px4_sih/summary.md).
Both traces go through the same metric functions (``step_metrics``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import step_metrics as sm
from .modes import FlightMode
from .setpoints import OffboardSetpoint, SetpointFrame
from .world import World
from .world_file import parse_world

# step name -> (axis index, command m/s, time of the zero command s, end of the window s)
STEPS: dict[str, tuple[int, float, float, float]] = {
    "vel_step_north_1": (0, 1.0, 7.87, 12.87),
    "vel_step_north_2": (0, 2.0, 7.87, 12.87),
    "vel_step_north_3": (0, 3.0, 7.87, 12.87),
    "vel_step_east_1": (1, 1.0, 7.87, 12.87),
    "vel_step_down_1": (2, 1.0, 2.95, 7.95),
    "vel_step_up_1": (2, -1.0, 2.95, 7.95),
    "vel_step_north_15_overlimit": (0, 15.0, 7.87, 13.87),
}
SINE = "vel_sine"
SINE_HZ, SINE_WINDOW = 0.25, (4.0, 16.0)


@dataclass
class Trace:
    """A flight as the metrics see it: velocity (NED) on one clock, attitude on another.

    ``vel`` is what PX4 reports and controls (the EKF's estimate); ``vel_true`` the physical truth.
    Acceleration is measured on the truth, loop responses (rise, sine) on the reported velocity.
    """

    t_s: np.ndarray
    vel: np.ndarray  # (n, 3)
    vel_true: np.ndarray  # (n, 3)
    cmd: np.ndarray  # (n, 3), the setpoint sent
    att_t_s: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {
        k: np.array([float(r[k]) if r[k] not in ("", "nan") else math.nan for r in rows]) for k in rows[0]
    }


def load_reference(data_dir: Path, name: str) -> Trace:
    main = _read_csv(data_dir / f"{name}.csv")
    att = _read_csv(data_dir / f"{name}_attitude.csv")
    vel = np.column_stack([main["vn"], main["ve"], main["vd"]])
    vel_true = np.column_stack([main["true_vn"], main["true_ve"], main["true_vd"]])
    cmd = np.column_stack([main["sp_vn"], main["sp_ve"], main["sp_vd"]])
    return Trace(main["t_s"], vel, vel_true, cmd, att["t_s"], att["roll"], att["pitch"])


def hover_world(seed: int = 1) -> World:
    """A SIH quadrotor airborne in offboard at 7 m, settled, with no estimator error and no wind."""
    cfg = parse_world(
        {
            "seed": seed,
            "uav": {
                "airframe": "sih-quadx",
                "start": {"on_ugv": False},
                "params": {"MIS_TAKEOFF_ALT": 7.0},
                "estimator_error": {"enabled": False},
            },
            "ugv": {"motion": None, "start": {"north_m": 50.0}},
            "wind": {"gust_sigma_m_s": 0.0},
        }
    )
    w = World(cfg)
    w.run_for(4.0)
    assert w.uav.arm().name == "ACCEPTED" and w.uav.takeoff().name == "ACCEPTED"
    w.run_for(20.0)  # climb, then settle in Hold
    hold = OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0)
    w.uav.offboard_setpoint(hold)
    assert w.uav.set_mode(FlightMode.OFFBOARD).name == "ACCEPTED"
    return w


def replay(reference: Trace, seed: int = 1) -> Trace:
    """Send the reference's setpoints (sample and hold, 100 Hz) to a hovering simulated SIH vehicle."""
    w = hover_world(seed)
    t_ref, cmd_ref = reference.t_s, reference.cmd
    t0 = float(t_ref[0])
    n = round((float(t_ref[-1]) - t0) * 100)
    ts, vel, cmds, roll, pitch = [], [], [], [], []
    for k in range(n):
        t = t0 + k * 0.01
        i = max(int(np.searchsorted(t_ref, t, side="right")) - 1, 0)
        c = cmd_ref[i]
        if not np.isnan(c).any():
            w.uav.offboard_setpoint(OffboardSetpoint(SetpointFrame.LOCAL_NED, vel_m_s=tuple(c), yaw_rad=0.0))
        w.run_for(0.01)
        e = w.uav.est
        ts.append(t)
        vel.append(e.vel_ned_m_s.copy())
        cmds.append(c)
        roll.append(e.roll_rad)
        pitch.append(e.pitch_rad)
    t_arr, v_arr = np.array(ts), np.array(vel)
    return Trace(t_arr, v_arr, v_arr, np.array(cmds), t_arr, np.array(roll), np.array(pitch))


def resample(trace: Trace, hz: float) -> Trace:
    """Velocity on an even grid at ``hz`` (LOCAL_POSITION_NED comes at 30 Hz on PX4)."""
    t = np.arange(trace.t_s[0], trace.t_s[-1], 1.0 / hz)

    def on_grid(a: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t, trace.t_s, a[:, i]) for i in range(3)])

    return Trace(
        t,
        on_grid(trace.vel),
        on_grid(trace.vel_true),
        on_grid(trace.cmd),
        trace.att_t_s,
        trace.roll,
        trace.pitch,
    )


def step_metrics(trace: Trace, name: str) -> dict[str, float]:
    axis, cmd, t_zero, t_end = STEPS[name]
    sign = math.copysign(1.0, cmd)
    v = trace.vel[:, axis] * sign
    if axis == 2:  # vertical steps: the loop's rise time
        return {"rise_of_final_s": sm.rise_of_final(trace.t_s, v, abs(cmd), 0.0, t_zero)}
    vt = trace.vel_true
    return {
        "peak_tilt_deg": sm.peak_tilt_deg(trace.att_t_s, trace.roll, trace.pitch, 0.0, t_zero),
        "peak_horizontal_accel_m_s2": sm.peak_horizontal_accel(trace.t_s, vt[:, 0], vt[:, 1], 0.0, t_end),
        "final_speed_m_s": float(np.mean(v[(trace.t_s >= t_zero - 2) & (trace.t_s < t_zero)])),
    }


def sine_metrics(trace: Trace) -> dict[str, float]:
    gain, lag = sm.sine_gain_phase(trace.t_s, trace.cmd[:, 0], trace.vel[:, 0], SINE_HZ, *SINE_WINDOW)
    return {"gain": gain, "phase_lag_deg": lag}


@dataclass(frozen=True, slots=True)
class Comparison:
    trace: str
    metric: str
    run1: float
    run2: float
    sim: float

    @property
    def reference(self) -> float:
        """The mean of the two recorded runs (PX4's run-to-run scatter is large: px4_sih/summary.md)."""
        return 0.5 * (self.run1 + self.run2)

    @property
    def relative_error(self) -> float:
        return (self.sim - self.reference) / abs(self.reference)


def _metrics(trace: Trace, name: str) -> dict[str, float]:
    return sine_metrics(trace) if name == SINE else step_metrics(trace, name)


def compare_all(data_dir: Path, seed: int = 1) -> list[Comparison]:
    """Every metric of every trace: both reference runs (data_dir and data_dir/run2) and the simulator."""
    out: list[Comparison] = []
    for name in [*STEPS, SINE]:
        run1 = load_reference(data_dir, name)
        run2 = load_reference(data_dir / "run2", name)
        sim = resample(replay(run1, seed), 30.0)
        m1, m2, ms = _metrics(run1, name), _metrics(run2, name), _metrics(sim, name)
        out.extend(Comparison(name, k, m1[k], m2[k], ms[k]) for k in m1)
    return out
