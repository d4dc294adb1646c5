"""Ground truth for the report: trajectory summaries and every touchdown of the UAV.

Only the simulator's truth goes in here, never what a vehicle reports about itself.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

from .airframes import airframe
from .multicopter import Contact
from .outcome import STILL_ON_DECK_S, TIPPED_DEG, outcome

if TYPE_CHECKING:
    from .world import World


@dataclass
class Touchdown:
    time_s: float
    on_ugv_deck: bool
    surface: str
    marker_distance_m: float  # horizontal, UAV centre to marker centre
    # ... the same in the UGV's frame: ahead of the marker along the UGV's heading, and to its right
    # (a landing behind a marker moving forward, by its speed x a delay, shows as a negative forward)
    marker_offset_fwd_right_m: tuple[float, float]
    rel_speed_m_s: float  # UAV relative to the surface it touched, 3D
    rel_vel_ned_m_s: tuple[float, float, float]
    uav_ned_m: tuple[float, float, float]
    ugv_speed_m_s: float
    tilt_deg: float  # the UAV's tilt from level as it touched
    ugv_clearance_m: float  # from the UAV's footprint (its rotors' span) to the UGV's (0: on the deck)
    footprint_on_deck: bool  # its four motors (its arms' span) over the deck as it touched
    bounces: int = 0  # lift-offs shorter than BOUNCE_S right after this touchdown
    bounce_rel_speed_m_s: float = 0.0  # the fastest of its bounces' contacts
    on_deck_after_s: bool | None = None  # at rest on the deck STILL_ON_DECK_S later (None: not yet seen)
    tipped_over: bool = False  # on its surface after this touchdown, it leant over TIPPED_DEG


@dataclass
class TrackSummary:
    start_ned_m: tuple[float, float, float] | None = None
    final_ned_m: tuple[float, float, float] | None = None
    distance_m: float = 0.0
    max_speed_m_s: float = 0.0
    max_height_m: float = 0.0
    samples: int = 0
    _last: tuple[float, float, float] | None = field(default=None, repr=False)

    def add(self, ned: tuple[float, float, float], speed_m_s: float) -> None:
        if self.start_ned_m is None:
            self.start_ned_m = ned
        if self._last is not None:
            self.distance_m += math.dist(ned, self._last)
        self._last = ned
        self.final_ned_m = ned
        self.max_speed_m_s = max(self.max_speed_m_s, speed_m_s)
        self.max_height_m = max(self.max_height_m, -ned[2])
        self.samples += 1

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("_last")
        return d


class TruthRecorder:
    SAMPLE_EVERY_S = 0.1
    BOUNCE_S = 0.5  # a hop shorter than this after a touchdown is a bounce, not a new flight

    STRUCK_BELOW_DECK_M = 0.02  # the UAV's underside this far under the deck's top, beside it: struck

    def __init__(self, world: World):
        self.world = world
        frame = airframe(world.config.uav.airframe)  # (an external PX4's too)
        self.uav_radius_m = frame.size_m / 2
        self.motor_offset_m = frame.motor_offset_m
        self.ugv_strikes_s: list[float] = []  # the UAV's footprint ran into the UGV's side, beside its deck
        self._striking = False
        self.touchdowns: list[Touchdown] = []
        self.liftoffs_s: list[float] = []
        self.uav = TrackSummary()
        self.ugv = TrackSummary()
        self._next_sample_s = 0.0
        self.max_away_m = 0.0  # the UAV's largest horizontal distance from the UGV, once it has flown
        self.bounce_contacts: list[Touchdown] = []  # the contacts of bounces (each touchdown's own)

    @property
    def first_liftoff_s(self) -> float | None:
        return self.liftoffs_s[0] if self.liftoffs_s else None

    def sample(self, t_s: float) -> None:
        """At the control rate: the strikes, the touchdowns' checks STILL_ON_DECK_S later; every
        SAMPLE_EVERY_S: the trajectories."""
        self._check_strike(t_s)
        self._check_still_on_deck(t_s)
        tr = self.world.uav_body.truth
        if tr.grounded and self.touchdowns and float(tr.rot[2, 2]) < math.cos(math.radians(TIPPED_DEG)):
            self.touchdowns[-1].tipped_over = True
        if t_s + 1e-9 < self._next_sample_s:
            return
        self._next_sample_s = t_s + self.SAMPLE_EVERY_S
        self.uav.add(tuple(round(float(v), 4) for v in tr.pos_ned_m), float(math.hypot(*tr.vel_ned_m_s)))
        b = self.world.ugv_body
        self.ugv.add((round(b.north_m, 4), round(b.east_m, 4), 0.0), abs(b.speed_m_s))
        self.max_away_m = max(
            self.max_away_m, math.hypot(tr.pos_ned_m[0] - b.north_m, tr.pos_ned_m[1] - b.east_m)
        )

    def _check_strike(self, t_s: float) -> None:
        """The UAV (its centre of mass, at rest at the surface's height) lower than the deck's top,
        its centre beside the deck and its footprint over the UGV's: it has hit the UGV's side, or
        the UGV has driven into it on the ground. Each such episode counts once."""
        pos, b = self.world.uav_body.truth.pos_ned_m, self.world.ugv_body
        if b.shape.height_m <= self.STRUCK_BELOW_DECK_M:  # a pad on the ground: it has no side to hit
            return
        low = pos[2] > -b.shape.height_m + self.STRUCK_BELOW_DECK_M
        striking = (
            low and not b.contains(pos[0], pos[1]) and b.clearance_m(pos[0], pos[1]) < self.uav_radius_m
        )
        if striking and not self._striking:
            self.ugv_strikes_s.append(round(t_s, 4))
        self._striking = striking

    def _check_still_on_deck(self, t_s: float) -> None:
        """STILL_ON_DECK_S after each touchdown: resting on the deck, its footprint inside it, and
        not lifted off since (a bounce is not a lift-off)."""
        tr = self.world.uav_body.truth
        for td in self.touchdowns:
            if td.on_deck_after_s is None and t_s + 1e-9 >= td.time_s + STILL_ON_DECK_S:
                stayed = not any(t > td.time_s for t in self.liftoffs_s)
                on_deck = tr.grounded and tr.surface.name == "ugv_deck"
                td.on_deck_after_s = bool(stayed and on_deck and self._footprint_on_deck())

    def _footprint_on_deck(self) -> bool:
        """All four motors (at +-motor_offset_m along both body axes) over the deck's rectangle."""
        tr, b = self.world.uav_body.truth, self.world.ugv_body
        m = self.motor_offset_m
        motors = (tr.pos_ned_m + tr.rot @ (f * m, r * m, 0.0) for f in (-1, 1) for r in (-1, 1))
        return all(b.contains(float(p[0]), float(p[1])) for p in motors)

    def liftoff(self, t_s: float) -> None:
        self.liftoffs_s.append(round(t_s, 4))

    def touchdown(self, t_s: float, contact: Contact) -> None:
        if self.touchdowns and self.liftoffs_s:
            last_off = self.liftoffs_s[-1]
            if t_s - last_off < self.BOUNCE_S and 0 <= last_off - self.touchdowns[-1].time_s < self.BOUNCE_S:
                self.liftoffs_s.pop()
                bounce = self._contact(t_s, contact)
                td = self.touchdowns[-1]
                td.bounces += 1
                td.bounce_rel_speed_m_s = max(td.bounce_rel_speed_m_s, bounce.rel_speed_m_s)
                self.bounce_contacts.append(bounce)  # judged as any touchdown
                return
        self.touchdowns.append(self._contact(t_s, contact))

    def _contact(self, t_s: float, contact: Contact) -> Touchdown:
        w = self.world
        pos = w.uav_body.truth.pos_ned_m
        mn, me, _ = w.marker_ned_m()
        c, s = math.cos(w.ugv_body.heading_rad), math.sin(w.ugv_body.heading_rad)
        dn, de = pos[0] - mn, pos[1] - me
        return Touchdown(
            time_s=round(t_s, 4),
            on_ugv_deck=contact.surface.name == "ugv_deck",
            surface=contact.surface.name,
            marker_distance_m=round(math.hypot(dn, de), 4),
            marker_offset_fwd_right_m=(round(c * dn + s * de, 4), round(-s * dn + c * de, 4)),
            rel_speed_m_s=round(contact.rel_speed_m_s, 4),
            rel_vel_ned_m_s=tuple(round(v, 4) for v in contact.rel_vel_ned_m_s),
            uav_ned_m=tuple(round(float(v), 4) for v in pos),
            ugv_speed_m_s=round(abs(w.ugv_body.speed_m_s), 4),
            tilt_deg=round(contact.tilt_deg, 2),
            ugv_clearance_m=round(self._footprint_clearance_m(pos, contact), 4),
            footprint_on_deck=contact.surface.name == "ugv_deck" and self._footprint_on_deck(),
        )

    def _footprint_clearance_m(self, pos, contact: Contact) -> float:
        if contact.surface.name == "ugv_deck":
            return 0.0
        return max(self.world.ugv_body.clearance_m(pos[0], pos[1]) - self.uav_radius_m, 0.0)  # 0: over it

    def outcome(self) -> tuple[str, list[str]]:
        """How the flight ends as things stand (outcome.py)."""
        w = self.world
        tr = w.uav_body.truth
        on_deck = tr.grounded and tr.surface.name == "ugv_deck"
        contacts = [asdict(t) for t in (*self.touchdowns, *self.bounce_contacts)]
        offboard = str(w.uav.nav_mode) == "OFFBOARD" and w.uav.armed
        return outcome(contacts, tr.grounded, on_deck, self.max_away_m, self.ugv_strikes_s, offboard)

    def _faults_report(self) -> list[dict]:
        """Every fault and when it fired; a false marker also with the frames that had it in view."""
        faults = self.world.faults.report()
        false = [f for f in faults if f["type"] == "false_marker"]
        cam = self.world.camera_if_built
        seen = (
            cam.false_in_view
            if cam is not None
            else [{"in_view_frames": 0, "first_in_view_s": None}] * len(false)
        )
        for f, counts in zip(false, seen, strict=True):  # the camera's, in the faults' order
            f.update(counts)
        return faults

    def report(self) -> dict:
        w = self.world
        verdict, why = self.outcome()
        return {
            "format": "offboard-lander/sim-report/1",
            "sim_time_s": round(w.time_s, 4),
            "seed": w.config.seed,
            "uav": {
                "airframe": str(w.config.uav.airframe) if w.external_uav is None else "external PX4",
                "trajectory": self.uav.as_dict(),
                "liftoffs_s": self.liftoffs_s,
                "touchdowns": [asdict(t) for t in self.touchdowns],
                "bounce_contacts": [asdict(t) for t in self.bounce_contacts],  # each bounce's own contact
                "final_armed": w.uav.armed,
                "final_mode": str(w.uav.nav_mode),
                "last_setpoint_s": None if w.external_uav is not None else w.uav.last_setpoint_s,
                "outcome": verdict,
                "unsafe_because": why,
                "max_distance_from_ugv_m": round(self.max_away_m, 2),
                "ugv_strikes_s": self.ugv_strikes_s,
            },
            "faults": self._faults_report(),
            "ugv": {
                "trajectory": self.ugv.as_dict(),
                "distance_driven_m": round(w.ugv_body.distance_m, 3),
                "final_mode": str(w.ugv.nav_mode),
            },
        }
