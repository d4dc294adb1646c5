"""A synthetic closed loop for the landing core: kinematic UAV, scripted UGV, synthetic tag fixes.

The UAV's velocity follows the command with a first-order lag; tags are seen at 30 Hz with noise
and latency when the UAV is within the camera's view cone and ``visible(t)`` says so.
``frame_jumps`` moves the UAV's local frame (an EKF reset): what it reports of its position, and
the tags' local positions computed from that, step by the jump; its velocity and the UGV's GPS do not.
``uav_stalls`` delays the UAV's state as the state node does when its event loop stalls: it stamps a
state with the time it is received (offboard_lander/vehicle/state_node.py), not when PX4 made it; the
core steps on that stamp, as actions/land_on_ugv.py does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from offboard_lander.landing.core import (
    LandingCore,
    LandingInputs,
    LandingOutput,
    Phase,
    Request,
    UavState,
    UgvReport,
)
from offboard_lander.landing.params import LandingParams
from offboard_lander.vision.transform import PoseHistory, TagObservation, VehiclePose

DECK_DOWN_M = -0.39  # the deck top in the UAV's local frame (it booted on the ground at 0)
DT = 0.01
VIEW_HALF_ANGLE_RAD = math.radians(30)


@dataclass
class Loop:
    params: LandingParams
    ugv: Callable[[float], tuple[tuple[float, float], tuple[float, float]]]  # t -> (pos, vel)
    visible: Callable[[float], bool] = lambda t: True
    ugv_silent: Callable[[float], bool] = lambda t: False  # True: no new UGV report (the last one repeats)
    uav_pos: np.ndarray = field(default_factory=lambda: np.array([-10.0, 20.0, -7.0]))
    tau_s: float = 0.3
    noise_m: float = 0.01
    latency_s: float = 0.035
    seed: int = 0
    log: list[LandingOutput] = field(default_factory=list)
    frame_jumps: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)  # (t_s, NED m)
    # (start, duration) s: from start the UAV's state stops advancing; at the end the state made at the
    # start arrives, stamped with its arrival, one tick later a fresh one (positions true to when made)
    uav_stalls: list[tuple[float, float]] = field(default_factory=list)
    # (n, e) m/s the UAV drifts off its horizontal setpoints while commanded down faster than 0.5 m/s
    # (PX4 SITL's SIH quadrotor in a 1.5 m/s descent: 0.2-0.3 m/s)
    descent_drift_m_s: tuple[float, float] = (0.0, 0.0)
    vertical_drift_m_s: float = 0.0  # NED down: the UAV drifts off its vertical setpoints so (an EKF's bias)
    false_markers: list[tuple[float, float]] = field(
        default_factory=list
    )  # (n, e) m: the tag's id, on the ground
    gps_jumps: list[tuple[float, float, tuple[float, float]]] = field(
        default_factory=list
    )  # (from s, to s, (n, e) m)

    def __post_init__(self):
        self.core = LandingCore(self.params)
        self.vel = np.zeros(3)
        self.drift = np.zeros(3)
        self.rng = np.random.default_rng(self.seed)
        self.pending: list[TagObservation] = []
        self.report: UgvReport | None = None
        self.landed = False
        self.t = 0.0
        self._next_frame = 0.0
        self._made: dict[int, UavState] = {}  # tick -> the UAV's state as made then (for uav_stalls)
        self._seen: UavState | None = None
        self.poses = PoseHistory()  # the poses the node fed the vision, as actions/land_on_ugv.py does

    def _tag(self, t: float) -> TagObservation | None:
        (n, e), _ = self.ugv(t)
        if not self.visible(t):
            return None
        return self._sighting(t, np.array([n, e, DECK_DOWN_M]))

    def _sighting(self, t: float, point_ned_m: np.ndarray) -> TagObservation | None:
        """A fix of a marker at ``point_ned_m`` (truth) if it is in the camera's view cone."""
        rel = point_ned_m - self.uav_pos
        height = rel[2]
        if height <= 0.05 or math.hypot(rel[0], rel[1]) > math.tan(VIEW_HALF_ANGLE_RAD) * height + 0.2:
            return None
        noise = self.rng.normal(0, self.noise_m * max(height, 0.3) / 3, 3)
        rel_seen = rel + noise  # local: from the poses held when it is processed (_located)
        return TagObservation(t, 16, tuple(rel_seen), (math.nan,) * 3, 0.1, 400 / max(height, 0.1))

    def _located(self, tag: TagObservation) -> TagObservation | None:
        pose = self.poses.at(tag.capture_time_s)  # None: no pose near it (a long stall), dropped
        if pose is None:
            return None
        local = np.add(pose.pos_ned_m, tag.rel_ned_m)
        return dataclasses.replace(tag, local_ned_m=tuple(float(x) for x in local))

    def frame_offset(self, t: float) -> np.ndarray:
        """Where the UAV's local frame puts it, minus where it is: the sum of the jumps so far."""
        return sum((np.array(j) for t_j, j in self.frame_jumps if t >= t_j), np.zeros(3))

    def run(self, seconds: float, until: Callable[[LandingOutput], bool] | None = None) -> LandingOutput:
        out = None
        for _ in range(round(seconds / DT)):
            t = self.t
            uav = self._uav_state(t)
            self.poses.add(VehiclePose(uav.t_s, 0.0, 0.0, 0.0, self.core.pose_ned_m(uav)))
            tags = []
            if t + 1e-9 >= self._next_frame:
                self._next_frame += 1 / 30
                tag = self._tag(t)
                if tag is not None:
                    self.pending.append(tag)
                for n_m, e_m in self.false_markers:  # the same id, lying on the ground
                    fake = self._sighting(t, np.array([n_m, e_m, 0.0]))
                    if fake is not None:
                        self.pending.append(fake)
            ready = [o for o in self.pending if o.capture_time_s + self.latency_s <= t]
            self.pending = [o for o in self.pending if o not in ready]
            tags = tuple(o for o in map(self._located, ready) if o is not None)  # on the poses held by now
            (n, e), (vn, ve) = self.ugv(t)
            if self.report is None or not self.ugv_silent(t):
                jn, je = sum((np.array(j) for t0, t1, j in self.gps_jumps if t0 <= t < t1), np.zeros(2))
                at = (n + 0.8 + jn, e - 0.5 + je, DECK_DOWN_M)  # GPS off by about 1 m, and any jump
                self.report = UgvReport(t, at, (vn, ve, 0.0))
            ugv = self.report
            out = self.core.step(LandingInputs(uav, ugv, tags), uav.t_s)  # as the app: on the state's stamp
            self.log.append(out)
            cmd = np.array(out.vel_ned_m_s)
            before = self.vel + self.drift  # the velocity reported with this position
            if self.landed:
                self.vel = np.array([vn, ve, 0.0])
            else:
                self.vel += (cmd - self.vel) * DT / self.tau_s
            drifting = cmd[2] > 0.5 and not self.landed
            self.drift = np.array([*self.descent_drift_m_s, 0.0]) if drifting else np.zeros(3)
            if not self.landed:
                self.drift[2] += self.vertical_drift_m_s
            # trapezoidal: the position moves as the reported velocities say (a consistent estimate)
            self.uav_pos = self.uav_pos + (before + self.vel + self.drift) / 2 * DT
            if self.uav_pos[2] >= DECK_DOWN_M and not self.landed:
                dn, de = n - self.uav_pos[0], e - self.uav_pos[1]
                if abs(dn) < 0.5 and abs(de) < 0.33:
                    self.uav_pos[2] = DECK_DOWN_M
                    self.landed = out.request is Request.LAND or self.core.phase in (
                        Phase.TOUCHDOWN,
                        Phase.DONE,
                    )
                    self.touchdown_error_m = math.hypot(dn, de)
            if self.landed:
                self.uav_pos[:2] += np.array([vn, ve]) * DT - self.vel[:2] * DT
            self.t += DT
            if until is not None and until(out):
                break
        return out

    def _uav_state(self, t: float) -> UavState:
        """What the state node holds at t: the state made now, unless a stall delays it."""
        tick = round(t / DT)
        vel = tuple(self.vel + self.drift)
        made = UavState(t, tuple(self.uav_pos + self.frame_offset(t)), vel, 0.0, self.landed)
        self._made[tick] = made
        self._made.pop(tick - 100, None)
        for start, duration in self.uav_stalls:
            first, last = round(start / DT), round((start + duration) / DT)
            if first <= tick < last and self._seen is not None:
                return self._seen  # nothing arrives: the last state, its stamp, held
            if tick == last:  # the first state queued in the stall arrives now
                self._seen = dataclasses.replace(self._made[first], t_s=t)
                return self._seen
        self._seen = made
        return made

    def phases(self) -> list[Phase]:
        seen = []
        for o in self.log:
            if not seen or seen[-1] is not o.phase:
                seen.append(o.phase)
        return seen


def straight(speed: float, heading_rad: float = 0.0):
    def f(t: float):
        return ((speed * t * math.cos(heading_rad), speed * t * math.sin(heading_rad)),
                (speed * math.cos(heading_rad), speed * math.sin(heading_rad)))  # fmt: skip

    return f


@dataclass
class Braking:
    """A UGV going north at ``speed`` that brakes at ``decel_m_s2`` to a stop from ``t_brake_s``
    (set it while the loop runs: the brake then starts wherever the landing is)."""

    speed: float
    decel_m_s2: float
    t_brake_s: float = math.inf

    def __call__(self, t: float):
        if t < self.t_brake_s:
            return (self.speed * t, 0.0), (self.speed, 0.0)
        s = min(t - self.t_brake_s, self.speed / self.decel_m_s2)
        n = self.speed * self.t_brake_s + self.speed * s - self.decel_m_s2 * s * s / 2
        return (n, 0.0), (self.speed - self.decel_m_s2 * s, 0.0)


def turning(speed: float = 1.0, radius_m: float = 10.0):
    """A UGV at ``speed`` on a circle of ``radius_m``, starting north from the origin, turning east."""
    w = speed / radius_m

    def f(t: float):
        return ((radius_m * math.sin(w * t), radius_m * (1 - math.cos(w * t))),
                (speed * math.cos(w * t), speed * math.sin(w * t)))  # fmt: skip

    return f
