"""Faults in a world: each fires once, when its trigger first holds (the world file's `faults:`,
sim_autopilot/fault_spec.py), and the world's parts ask what is active now.

Both the real-time simulator and lockstep step the same world, so a fault means the same in both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .fault_spec import Fault


@dataclass(frozen=True, slots=True)
class Fired:
    fault: Fault
    t_s: float

    def active(self, t_s: float) -> bool:
        """Within its duration (a fault without one: from when it fired on)."""
        duration = getattr(self.fault, "duration_s", None)
        return t_s >= self.t_s and (duration is None or t_s < self.t_s + duration)


class Faults:
    def __init__(self, faults: list[Fault], rng: np.random.Generator | None = None):
        self.faults = list(faults)
        self.rng = rng if rng is not None else np.random.default_rng(0)  # packet_loss's draws
        self._pending = list(faults)
        self.fired: list[Fired] = []
        self.new: list[Fired] = []  # what fired at the last update (one-shot effects act on it)
        self._highest_m = -math.inf  # the UAV's greatest height above the deck since it last lifted off

    def update(
        self,
        t_s: float,
        liftoff_s: float | None,
        height_m: float,
        off_marker_m: float,
        descending: bool,
        grounded: bool,
    ) -> None:
        """Fire what is due: ``height_m``, the UAV's true height above the deck; ``off_marker_m``, its
        horizontal distance to the marker; ``descending``, coming down; ``grounded``, resting."""
        self.new = []
        if grounded:  # a height trigger is for the next descent, from higher up than it
            self._highest_m = -math.inf
        elif liftoff_s is not None:
            self._highest_m = max(self._highest_m, height_m)
        for fault in list(self._pending):
            w = getattr(fault, "when", None)
            due = w is None or (
                (w.at_s is not None and t_s >= w.at_s)
                or (
                    w.after_liftoff_s is not None
                    and liftoff_s is not None
                    and t_s >= liftoff_s + w.after_liftoff_s
                )
                or (
                    w.below_height_m is not None
                    and descending
                    and self._highest_m > w.below_height_m  # coming down to it, not climbing through it
                    and height_m < w.below_height_m
                    and off_marker_m <= w.within_m
                )
            )
            if due:
                self._pending.remove(fault)
                fired = Fired(fault, t_s)
                self.fired.append(fired)
                self.new.append(fired)

    def active(self, kind: str, t_s: float, target: str | None = None) -> list[Fault]:
        return [
            f.fault
            for f in self.fired
            if f.fault.type == kind
            and f.active(t_s)
            and (target is None or getattr(f.fault, "target", None) == target)
        ]

    def deaf(self, target: str, t_s: float) -> bool:
        """The target hears nothing now (a link_loss both ways)."""
        return any(f.both_ways for f in self.active("link_loss", t_s, target))

    def packet_lost(self, target: str, t_s: float) -> bool:
        """Whether one packet to or from the target is lost now (its packet_loss faults; a lost link
        is handled by its own rule: it hears, and says nothing)."""
        losses = self.active("packet_loss", t_s, target)
        return bool(losses) and self.rng.random() < 1.0 - math.prod(1.0 - f.fraction for f in losses)

    def offset_ne_m(self, target: str, t_s: float) -> tuple[float, float]:
        """What the target's reported position is off by now: its GPS jumps while they last, and
        its frame's resets for good."""
        n = e = 0.0
        for f in self.fired:
            if f.fault.type in ("gps_jump", "ekf_reset") and f.fault.target == target and f.active(t_s):
                n, e = n + f.fault.north_m, e + f.fault.east_m
        return n, e

    def gust_ne_m_s(self, t_s: float) -> tuple[float, float]:
        gusts = self.active("gust", t_s)
        return sum(g.north_m_s for g in gusts), sum(g.east_m_s for g in gusts)

    def ugv_turn_rad_s(self, t_s: float) -> float:
        return sum(math.radians(f.rate_deg_s) for f in self.active("ugv_turn", t_s))

    def report(self) -> list[dict]:
        """Every fault, and when it fired (None: never)."""
        fired = {id(f.fault): round(f.t_s, 3) for f in self.fired}
        return [{**f.model_dump(), "fired_s": fired.get(id(f))} for f in self.faults]
