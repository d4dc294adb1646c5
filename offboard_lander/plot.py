"""`offboard-lander plot`: what happened in a flight (from its log), and the benchmark's results.

A flight: the paper's Figure 5 (UAV and UGV positions over time, the landing phases shaded), its
Figure 4 (the estimated UGV velocity converging to the true one, or to the UGV's own report when
the log has no truth), the horizontal error, and the commanded velocities.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .flightlog import read_log

PHASE_COLOURS = {
    "search": "#dddddd", "estimate": "#ffe08a", "follow": "#a8d5ff", "descend": "#b7e4a8",
    "reacquire": "#ffb3b3", "touchdown": "#c9b3ff", "done": "#eeeeee", "abort": "#ff8080",
}  # fmt: skip
FLIGHT_PANELS = (
    "Positions (Fig. 5 of the paper)",
    "UGV velocity estimate (Fig. 4 of the paper)",
    "Horizontal error",
    "Commanded velocity",
)


def _floats(col: list[str]) -> list[float]:
    return [float(x) if x else math.nan for x in col]


def _shade(ax, t: list[float], phases: list[str]) -> None:
    """The landing's phases; the other actions' ticks (takeoff, goto ...) stay unshaded."""
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            if phases[start] in PHASE_COLOURS:
                ax.axvspan(t[start], t[min(i, len(t) - 1)], color=PHASE_COLOURS[phases[start]],
                           alpha=0.6, lw=0, label=phases[start])  # fmt: skip
            start = i


def plot_flight(log_path: str | Path, out_path: str | Path) -> plt.Figure:
    cols = read_log(log_path)
    t0 = float(cols["t_s"][0])
    t = [float(x) - t0 for x in cols["t_s"]]
    phases = cols["phase"]
    truth = "true_marker_n_m" in cols
    fig, axes = plt.subplots(4, 1, figsize=(10, 12), sharex=True)
    for ax, title in zip(axes, FLIGHT_PANELS, strict=True):
        _shade(ax, t, phases)
        ax.set_title(title)
        ax.grid(alpha=0.3)
    pos, vel, err, cmd = axes
    pos.plot(t, _floats(cols["uav_n_m"]), "b-", label="UAV north")
    pos.plot(t, _floats(cols["uav_e_m"]), "b--", label="UAV east")
    ugv_n, ugv_e = ("true_marker_n_m", "true_marker_e_m") if truth else ("ugv_n_m", "ugv_e_m")
    pos.plot(t, _floats(cols[ugv_n]), "r-", label="UGV north" + (" (truth)" if truth else " (reported)"))
    pos.plot(t, _floats(cols[ugv_e]), "r--", label="UGV east")
    pos.set_ylabel("local NED [m]")
    vel.plot(t, _floats(cols["est_vn_m_s"]), "g-", label="estimate north")
    vel.plot(t, _floats(cols["est_ve_m_s"]), "g--", label="estimate east")
    ref_n, ref_e = ("true_ugv_vn_m_s", "true_ugv_ve_m_s") if truth else ("ugv_vn_m_s", "ugv_ve_m_s")
    vel.plot(
        t, _floats(cols[ref_n]), "k-", lw=1, label="UGV north" + (" (truth)" if truth else " (reported)")
    )
    vel.plot(t, _floats(cols[ref_e]), "k--", lw=1, label="UGV east")
    vel.set_ylabel("[m/s]")
    en, ee = _floats(cols["err_n_m"]), _floats(cols["err_e_m"])
    err.plot(t, [math.hypot(a, b) for a, b in zip(en, ee, strict=True)], "m-", label="|tag - UAV| (lander)")
    if truth:
        un, ue = _floats(cols["true_uav_n_m"]), _floats(cols["true_uav_e_m"])
        mn, me = _floats(cols["true_marker_n_m"]), _floats(cols["true_marker_e_m"])
        err.plot(t, [math.hypot(a - c, b - d) for a, b, c, d in zip(mn, me, un, ue, strict=True)], "k-", lw=1,
                 label="|marker - UAV| (truth)")  # fmt: skip
    err.axhline(0.1, color="grey", ls=":", label="0.1 m band")
    err.set_yscale("log")
    err.set_ylabel("[m]")
    for axis, style in (("n", "-"), ("e", "--"), ("d", ":")):
        cmd.plot(t, _floats(cols[f"sp_v{axis}_m_s"]), style, label=f"v{axis}")
    cmd.set_ylabel("[m/s]")
    cmd.set_xlabel("time since the log started [s]")
    for i, ax in enumerate(axes):
        handles, labels = ax.get_legend_handles_labels()
        seen = dict(zip(labels, handles, strict=True))  # one entry per phase, in the top panel only
        keep = {k: h for k, h in seen.items() if i == 0 or k not in PHASE_COLOURS}
        ax.legend(keep.values(), keep.keys(), loc="upper right", fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    return fig


SPEED = re.compile(r"(\d+(?:\.\d+)?) m/s")


def plot_bench(result_path: str | Path, out_path: str | Path) -> plt.Figure:
    """Success rate and touchdown error versus UGV speed, both presets (the paper's rows)."""
    summary = json.loads(Path(result_path).read_text())["summary"]
    fig, (ok_ax, err_ax) = plt.subplots(1, 2, figsize=(11, 4))
    for preset, colour in (("paper", "tab:orange"), ("default", "tab:blue")):
        rows = [r for r in summary if r["preset"] == preset and r["row"].startswith("paper")]
        v = [float(SPEED.search(r["row"]).group(1)) for r in rows]
        ok_ax.plot(v, [100 * r["success"] for r in rows], "o-", color=colour, label=preset)
        for key, style, what in (("touchdown_median_m", "o-", "median"), ("touchdown_p95_m", "s--", "p95")):
            err = [r[key] for r in rows]  # None: infinite (trials that never touched down)
            err_ax.plot(
                v, [math.nan if e is None else e for e in err], style, color=colour, label=f"{preset} {what}"
            )
            for x in (x for x, e in zip(v, err, strict=True) if e is None):
                err_ax.annotate("inf", (x, 0), color=colour, fontsize=7)  # off the chart
    ok_ax.set(title="Landed on the deck", xlabel="UGV speed [m/s]", ylabel="[%]", ylim=(0, 105))
    err_ax.set(title="Touchdown error, all trials", xlabel="UGV speed [m/s]", ylabel="[m]")
    for ax in (ok_ax, err_ax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    return fig
