"""The ``px4_precland`` strategy's half of land_on_ugv: PX4's precision landing takes the descent.

Once the landing core has acquired the tag (its ESTIMATE), the UAV gets the deck's velocity as its
setpoint and PX4 is switched to AUTO.PRECLAND (src/modules/navigator/precland.cpp); from then on
every sighting near the last one (the core's gating has stopped: GATE_M, carried on by the UGV's
velocity) goes to PX4 as LANDING_TARGET (vehicle/landing_target.py), and the app only watches:

- done: PX4 says landed, its touchdown judged on the deck by the camera (``deck_offset_m``: the
  last sighting taken low, the deck's drive while PX4 came down the rest at its crawl, within
  ``deck_radius_m`` of the marker's centre); `landed_and_disarmed` then waits for the disarm;
- failed (the mission's emergency follows): the touchdown off the deck, or with no low sighting to
  judge it by; a disarm in the air; PX4 out of AUTO.PRECLAND in the air for PRECLAND_LEFT_S (the
  pilot, a failsafe); PX4 descending with no target sent for BLIND_DESCENT_S while not low over
  the tag (its fallback lands wherever it is), or OFF_TAG_M off the tag for OFF_TAG_S (its
  estimator not running); LANDING_TARGETs failing to go out for SEND_OUTAGE_S; the deadline.
The manager hears the phase: DESCEND while PX4 descends, TOUCHDOWN once the camera puts the UAV
within the landing's ``touchdown_height_m`` of the deck (an emergency there lands at once, as in
the offboard landing: no climb off a deck it stands on); the heights are the camera's, never the
UGV's GPS altitude.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from ..clock import Clock
from ..errors import ActionError, LinkError
from ..landing.core import Phase, UgvReport
from ..vehicle.interface import Vehicle, VehicleState
from ..vehicle.landing_target import TargetForm, landing_target
from ..vision.transform import PoseHistory, TagObservation
from .common import StaleWatch, Ticker

log = logging.getLogger(__name__)

PRECLAND_LEFT_S = 0.5  # out of the mode this long in the air (a report heard late is no change)
SEND_OUTAGE_S = 2.0  # PX4 holds a target PLD_BTOUT (5 s): a shorter outage of the link is ridden out
# the touchdown judged on a sighting at most this old: the camera loses the tag in the last
# decimetres, and PX4's land detector says landed seconds after the touchdown (its three stages,
# waiting for the EKF's height to settle: 5 s after the last sighting in lockstep on SIH's EKF)
SIGHTING_MAX_AGE_S = 10.0
LOW_SIGHTING_M = 1.5  # ... and at most this high over the tag: where the touchdown is decided
LAND_CRAWL_M_S = 0.3  # PX4's MPC_LAND_CRWL: its descent in the last metre, with a distance sensor
DECK_STILL_M_S = 0.2  # a deck reported slower is taken as still: a GPS velocity's noise
GATE_M = 1.0  # a sighting this far from the last one, carried on by the UGV's velocity: another marker
GATE_RESEED_S = 3.0  # ... unless nothing passed for this long: the track is lost, start it afresh
OFF_TAG_M = 1.0  # PX4 descending this far from the tag (the camera's view) ...
OFF_TAG_S = 3.0  # ... this long: it is not landing on it (its estimator not running, its fallback)
FRESH_SIGHTING_S = 0.5
BLIND_DESCENT_S = 5.0  # PX4's LAND with no target this long: its fallback (PLD_BTOUT's default)


@dataclass(frozen=True, slots=True)
class Px4Precland:
    """How PX4's precision landing is fed and judged (the mission's landing and ugv sections)."""

    target_form: TargetForm = TargetForm.LOCAL_NED
    marker_size_m: float = 0.4
    camera_offset_body_m: tuple[float, float, float] = (0.0, 0.0, -0.10)
    deck_radius_m: float = 0.33  # a touchdown this close to the marker's centre is on the deck
    rest_height_m: float = 0.0  # the UAV's reference point over the deck when it stands on it


def _low(sighting: TagObservation | None) -> bool:
    """A sighting taken at most LOW_SIGHTING_M over the tag: where the touchdown is decided."""
    return sighting is not None and sighting.rel_ned_m[2] <= LOW_SIGHTING_M


def deck_offset_m(sighting: TagObservation | None, ugv: UgvReport, t_s: float) -> float | None:
    """How far the marker's centre is from the UAV at ``t_s``, horizontally, by the camera: the last
    sighting's offset, taken at most LOW_SIGHTING_M over the tag and SIGHTING_MAX_AGE_S ago, with
    the deck's drive (the UGV's reported velocity) while PX4 comes down the rest on the last target.
    None without such a sighting. No EKF in it: on the ground PX4 SITL's drifts a metre in 5 s."""
    if not _low(sighting):
        return None
    age_s = t_s - sighting.capture_time_s
    if age_s > SIGHTING_MAX_AGE_S:
        return None
    # the deck drives on while the UAV comes down the rest at PX4's crawl (a stale target held), no
    # longer: on the deck the UAV drives with it, and the GPS velocity's noise would add up
    dt = min(age_s, sighting.rel_ned_m[2] / LAND_CRAWL_M_S)
    vn, ve = ugv.vel_ned_m_s[:2] if math.hypot(*ugv.vel_ned_m_s[:2]) >= DECK_STILL_M_S else (0.0, 0.0)
    n, e = sighting.rel_ned_m[0] + vn * dt, sighting.rel_ned_m[1] + ve * dt
    return math.hypot(n, e)


def camera_height_m(sighting: TagObservation | None, rest_height_m: float, t_s: float) -> float | None:
    """The UAV's height over the deck by the camera: the last low sighting's (LOW_SIGHTING_M at most),
    less the reference point's height at rest, less PX4's crawl since; None without one."""
    if not _low(sighting):
        return None
    return sighting.rel_ned_m[2] - rest_height_m - LAND_CRAWL_M_S * max(t_s - sighting.capture_time_s, 0.0)


class Px4Landing:
    """The hand-over, the LANDING_TARGETs and the watch, for one landing."""

    def __init__(self, uav: Vehicle, clock: Clock, how: Px4Precland, poses: PoseHistory):
        self.uav, self.clock, self.how, self.poses = uav, clock, how, poses
        self.handed_over_s: float | None = None
        self.sent = 0
        self._sighting: TagObservation | None = None  # the latest one sent
        self._sent_s: float | None = None  # when a target last went out
        self._failing_since: float | None = None
        self._deck_vel_ne_m_s = (0.0, 0.0)  # the UGV's, as last reported
        self.gated = 0  # sightings not sent: too far from the track (another marker)

    async def send(self, obs: TagObservation) -> None:
        """A sighting, once PX4 has the descent (the core had accepted the tag by then)."""
        if self.handed_over_s is None or not self._on_track(obs):
            return
        # PX4 turns the angular form into NED with its attitude on receipt: the app's latest
        pose = self.poses.latest()
        how = self.how
        target = None if pose is None else landing_target(
            obs, pose, how.target_form, how.marker_size_m, how.camera_offset_body_m, how.rest_height_m
        )  # fmt: skip
        if target is None:
            return
        try:
            await self.uav.send_landing_target(target)
        except LinkError as err:
            now = self.clock.now()
            self._failing_since = now if self._failing_since is None else self._failing_since
            if now - self._failing_since > SEND_OUTAGE_S:
                raise ActionError(f"LANDING_TARGETs not sent for {SEND_OUTAGE_S:.0f} s: {err}") from None
            log.warning("%s", err)
            return
        self._failing_since, self._sent_s, self._sighting = None, self.clock.now(), obs
        self.sent += 1

    def _on_track(self, obs: TagObservation) -> bool:
        """Near the last sighting sent, carried on by the UGV's velocity (the core's own gating has
        stopped with it); the first, and any once nothing passed for GATE_RESEED_S, start it."""
        last = self._sighting
        if last is None or obs.capture_time_s - last.capture_time_s > GATE_RESEED_S:
            return True
        dt = obs.capture_time_s - last.capture_time_s
        n = last.local_ned_m[0] + self._deck_vel_ne_m_s[0] * dt
        e = last.local_ned_m[1] + self._deck_vel_ne_m_s[1] * dt
        if math.hypot(obs.local_ned_m[0] - n, obs.local_ned_m[1] - e) <= GATE_M:
            return True
        self.gated += 1
        return False

    async def watch(
        self,
        ugv: Vehicle,
        report_of: Callable[[VehicleState], UgvReport],
        touchdown_height_m: float,
        deadline_s: float,
        on_phase: Callable[[Phase], None],
    ) -> None:
        """The hand-over, then the watch till PX4 has disarmed on the deck (the module's rules).
        ``report_of``: the UGV's report (and the vision fed) for a state of the UAV."""
        uav, clock = self.uav, self.clock
        st = uav.state()
        report = report_of(st)
        # the deck's velocity, which MAVSDK re-sends while the mode command is on its way: no chase
        # setpoint left behind, no stop against a deck driving on under the UAV
        await uav.set_velocity_ned((*report.vel_ned_m_s[:2], 0.0), st.yaw_rad)
        await uav.precision_land()
        self.handed_over_s = clock.now()
        on_phase(Phase.DESCEND)
        log.info("the tag acquired: PX4's precision landing descends (%s targets)", self.how.target_form)
        ticker, stale = Ticker(clock), StaleWatch(uav, clock)
        left_s = off_since = None
        phase = Phase.DESCEND
        while True:
            st = uav.state()
            report = report_of(st)
            self._deck_vel_ne_m_s = report.vel_ned_m_s[:2]
            if not st.armed:
                if st.landed_state not in ("ON_GROUND", "UNKNOWN"):
                    raise ActionError("PX4 disarmed in the air during its precision landing")
                self._judge_touchdown(st, report)  # disarmed before its landed state showed
                on_phase(Phase.DONE)
                return
            if st.landed_state == "ON_GROUND":  # the touchdown: on the deck? PX4 disarms next
                self._judge_touchdown(st, report)
                on_phase(Phase.DONE)
                return
            stale.check(st)
            if st.flight_mode != "PRECLAND":  # on the ground (above) PX4 switches itself as it disarms
                left_s = clock.now() if left_s is None else left_s
                if clock.now() - left_s > PRECLAND_LEFT_S:
                    raise ActionError(f"PX4's precision landing ended in {st.flight_mode}, in the air")
            else:
                left_s = None
            landing = st.landed_state == "LANDING"
            height_m = camera_height_m(self._sighting, self.how.rest_height_m, st.t_s)
            now_phase = (
                Phase.TOUCHDOWN
                if landing and height_m is not None and height_m < touchdown_height_m
                else Phase.DESCEND
            )
            if now_phase is not phase:
                phase = now_phase
                on_phase(phase)
            last_s = self._sent_s if self._sent_s is not None else self.handed_over_s
            low = height_m is not None and height_m < 1.0
            if landing and clock.now() - last_s > BLIND_DESCENT_S and not low:
                raise ActionError(
                    f"PX4 descends with no target sent for {BLIND_DESCENT_S:.0f} s, and not low over the tag "
                    "(its fallback: a plain land wherever it is)"
                )
            off_m = self._fresh_offset_m(st.t_s)
            if not (landing and off_m is not None and off_m > OFF_TAG_M):
                off_since = None
            elif off_since is None:
                off_since = clock.now()
            if off_since is not None and clock.now() - off_since > OFF_TAG_S:
                raise ActionError(f"PX4 descends {off_m:.1f} m off the tag: not landing on it")
            if clock.now() > deadline_s:
                raise ActionError("PX4's precision landing not finished within the landing's timeout")
            await ticker.wait()

    def _fresh_offset_m(self, t_s: float) -> float | None:
        s = self._sighting
        if s is None or t_s - s.capture_time_s > FRESH_SIGHTING_S:
            return None
        return math.hypot(s.rel_ned_m[0], s.rel_ned_m[1])

    def _judge_touchdown(self, st: VehicleState, report: UgvReport) -> None:
        off_m = deck_offset_m(self._sighting, report, st.t_s)
        if off_m is None:
            raise ActionError(
                f"PX4 touched down with no sighting of the tag within {LOW_SIGHTING_M:.1f} m over it in "
                f"its last {SIGHTING_MAX_AGE_S:.0f} s: not known to be on the deck"
            )
        if off_m > self.how.deck_radius_m:
            raise ActionError(f"PX4 touched down {off_m:.2f} m from the marker's centre: off the deck")
        log.info("PX4's precision landing touched down %.2f m from the marker's centre", off_m)
