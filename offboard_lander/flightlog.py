"""The flight log: one CSV row per control tick, the same for real flights, real-time simulation
and lockstep trials. Flat, named columns (units in the names), so that pandas (``read_csv``) and
PlotJuggler open it directly; blank cells where a value is unknown (no tag this tick, no estimate).

Columns: time and phase; the UAV's state (local NED) and flight mode; the UGV as reported (the
UAV's local NED); the tags seen this tick; the estimate; the horizontal error and height; the
setpoint and any request; the transition's reason. Extra columns (a simulator's ground truth) are
appended by name. The landing's ticks fill them all; the other actions' ticks (phase: the action's
name, such as takeoff or goto) fill the time, phase and states, and the velocity setpoint while in
OFFBOARD.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from .errors import LanderError
from .landing.core import LandingInputs, LandingOutput, UgvReport
from .vehicle.interface import VehicleState

COLUMNS = (
    "t_s", "phase",
    "uav_n_m", "uav_e_m", "uav_d_m", "uav_vn_m_s", "uav_ve_m_s", "uav_vd_m_s", "uav_yaw_rad", "uav_mode",
    "ugv_n_m", "ugv_e_m", "ugv_d_m", "ugv_vn_m_s", "ugv_ve_m_s",
    "tags", "tag_n_m", "tag_e_m", "tag_d_m", "tag_capture_s",
    "est_n_m", "est_e_m", "est_vn_m_s", "est_ve_m_s", "est_sigma_m_s", "est_converged",
    "err_n_m", "err_e_m", "height_m",
    "sp_vn_m_s", "sp_ve_m_s", "sp_vd_m_s", "request", "transition",
)  # fmt: skip


class FlightLogError(LanderError):
    """A flight log that cannot be written or read."""


def _f(v: float | None, digits: int = 4) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


OPTIONAL = frozenset({"uav_mode"})  # absent from the logs of older versions


def tick_row(out: LandingOutput, inputs: LandingInputs, mode: str = "") -> dict[str, str]:
    """One tick of the landing, flattened (``mode``: the UAV's flight mode, where known)."""
    uav, ugv, est = inputs.uav, inputs.ugv, out.estimate
    tag = max(inputs.tags, key=lambda o: o.capture_time_s) if inputs.tags else None
    row = {
        "t_s": _f(out.t_s, 3),
        "phase": str(out.phase),
        "uav_yaw_rad": _f(uav.yaw_rad),
        "uav_mode": mode,
        "tags": str(len(inputs.tags)),
        "height_m": _f(out.height_m),
        "request": "" if out.request == "none" else str(out.request),
        "transition": out.transition.reason if out.transition else "",
    }
    for i, axis in enumerate("ned"):
        row[f"uav_{axis}_m"] = _f(uav.pos_ned_m[i])
        row[f"uav_v{axis}_m_s"] = _f(uav.vel_ned_m_s[i])
        row[f"sp_v{axis}_m_s"] = _f(out.vel_ned_m_s[i])
        row[f"ugv_{axis}_m"] = _f(ugv.deck_ned_m[i]) if ugv else ""
        row[f"tag_{axis}_m"] = _f(tag.local_ned_m[i]) if tag else ""
    for i, axis in enumerate("ne"):
        row[f"ugv_v{axis}_m_s"] = _f(ugv.vel_ned_m_s[i]) if ugv and ugv.vel_ned_m_s else ""
        row[f"est_{axis}_m"] = _f(est.pos_ne_m[i]) if est else ""
        row[f"est_v{axis}_m_s"] = _f(est.vel_ne_m_s[i]) if est else ""
        row[f"err_{axis}_m"] = _f(out.error_ne_m[i]) if out.error_ne_m else ""
    row["tag_capture_s"] = _f(tag.capture_time_s, 3) if tag else ""
    row["est_sigma_m_s"] = _f(est.vel_sigma_m_s) if est and math.isfinite(est.vel_sigma_m_s) else ""
    row["est_converged"] = ("1" if est.converged else "0") if est else ""
    return row


def state_row(
    phase: str, uav: VehicleState, ugv: UgvReport | None, sp_ned_m_s: tuple[float, float, float] | None
) -> dict[str, str]:
    """One tick outside the landing (``phase``: the action, e.g. takeoff, goto): the states, and
    the velocity setpoint (``sp_ned_m_s``) where one is being flown."""
    row = {"t_s": _f(uav.t_s, 3), "phase": phase, "uav_yaw_rad": _f(uav.yaw_rad), "uav_mode": uav.flight_mode}
    for i, axis in enumerate("ned"):
        row[f"uav_{axis}_m"] = _f(uav.pos_ned_m[i])
        row[f"uav_v{axis}_m_s"] = _f(uav.vel_ned_m_s[i])
        row[f"ugv_{axis}_m"] = _f(ugv.deck_ned_m[i]) if ugv else ""
        row[f"sp_v{axis}_m_s"] = _f(sp_ned_m_s[i]) if sp_ned_m_s else ""
    for i, axis in enumerate("ne"):
        row[f"ugv_v{axis}_m_s"] = _f(ugv.vel_ned_m_s[i]) if ugv and ugv.vel_ned_m_s else ""
    return row


@dataclass
class FlightLog:
    """Writes rows as they come (flushed every second of flight), so a crash keeps the log."""

    path: Path
    extra_columns: tuple[str, ...] = ()
    _file: IO[str] | None = None
    _writer: csv.DictWriter | None = None
    _last_flush_s: float = -math.inf
    _last_t_s: float = -math.inf

    def __enter__(self) -> FlightLog:
        try:
            self._file = self.path.open("w", newline="")
        except OSError as err:
            raise FlightLogError(f"{self.path}: cannot write the flight log: {err.strerror}") from None
        self._writer = csv.DictWriter(self._file, fieldnames=[*COLUMNS, *self.extra_columns])
        self._writer.writeheader()
        return self

    def write(
        self, out: LandingOutput, inputs: LandingInputs, extra: dict[str, float] | None = None, mode: str = ""
    ) -> None:
        """A landing tick."""
        self._emit(out.t_s, tick_row(out, inputs, mode), extra)

    def write_state(
        self,
        phase: str,
        uav: VehicleState,
        ugv: UgvReport | None,
        sp_ned_m_s: tuple[float, float, float] | None = None,
        extra: dict[str, float] | None = None,
    ) -> None:
        """A tick of any other action (state_row); none while the state is not newer than the log."""
        if uav.t_s > self._last_t_s:
            self._emit(uav.t_s, state_row(phase, uav, ugv, sp_ned_m_s), extra)

    def _emit(self, t_s: float, row: dict[str, str], extra: dict[str, float] | None) -> None:
        if extra:
            row.update({k: _f(v) for k, v in extra.items()})
        self._writer.writerow(row)
        self._last_t_s = max(self._last_t_s, t_s)
        if t_s - self._last_flush_s >= 1.0:
            self._file.flush()
            self._last_flush_s = t_s

    def __exit__(self, *exc) -> None:
        if self._file is not None:
            self._file.close()


def read_log(path: str | Path) -> dict[str, list[str]]:
    """The log's columns by name (strings; blank where unknown)."""
    p = Path(path)
    try:
        with p.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = set(COLUMNS) - OPTIONAL - set(reader.fieldnames or ())
            if missing:
                raise FlightLogError(f"{p}: not a flight log (missing columns: {', '.join(sorted(missing))})")
            columns: dict[str, list[str]] = {name: [] for name in reader.fieldnames}
            for row in reader:
                for name, value in row.items():
                    columns[name].append(value)
    except OSError as err:
        raise FlightLogError(f"{p}: cannot read the flight log: {err.strerror}") from None
    except (csv.Error, UnicodeDecodeError) as err:
        raise FlightLogError(f"{p}: not a CSV flight log ({err})") from None
    return columns
