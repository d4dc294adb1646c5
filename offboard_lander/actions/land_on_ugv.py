"""land_on_ugv: the async shell that feeds the landing core at 100 Hz and flies its setpoints.

Two tasks in one TaskGroup: the vision pipeline (camera -> tag observations; the camera is opened
for the landing and closed after it) and the control
loop (vehicle states + the UGV's report + new observations -> core.step -> setpoint). The UGV's
state is asked for only while this action runs (the paper's on-demand state exchange). On the deck
the loop goes on streaming (the deck's velocity, pressing down) while PX4's disarm is asked for in
the background, till PX4 has disarmed (``Disarming``). On any failure before the touchdown the UAV
gets a zero-velocity setpoint before the error propagates (the MissionManager then holds and lands,
or lands at once in the last centimetres): it never flies on a stale setpoint.

With ``px4_precland`` (docs/precland.md) the control loop hands the descent to PX4's AUTO.PRECLAND
once the tag is acquired (the core's ESTIMATE), then only watches while the vision task sends the
sightings as LANDING_TARGET (actions/px4_precland.py: the rules of the watch).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from ..clock import Clock
from ..errors import ActionError, CommandRefused, FrameSourceError, LanderError, LinkError, first_error
from ..landing.core import (
    STANDING,
    LandingCore,
    LandingInputs,
    LandingOutput,
    Phase,
    Request,
    Transition,
    UavState,
    UgvReport,
)
from ..landing.params import LandingParams
from ..vehicle.geo import local_ned_m
from ..vehicle.interface import Vehicle, VehicleState
from ..vision.frames import FrameSource, LocalTimeFrames
from ..vision.pipeline import (
    FROZEN_REASON,
    STALL_REASON,
    UNDECODABLE_REASON,
    WRONG_SIZE_REASON,
    VisionPipeline,
)
from ..vision.prediction import TagPrediction
from ..vision.transform import TagObservation, VehiclePose
from .common import StaleWatch, Ticker, landed_and_disarmed, start_offboard, zero_velocity
from .px4_precland import Px4Landing, Px4Precland

log = logging.getLogger(__name__)
# what counts towards a camera outage (a frame of another size than the calibration's is never measured)
NO_LIVE_FRAME = (STALL_REASON, FROZEN_REASON, UNDECODABLE_REASON, WRONG_SIZE_REASON)
TRACK_PREDICTION_RADIUS_M = 1.0  # the tag expected this close to the landing's converged track
DISARM_RETRY_S = 1.0  # on the deck, PX4's disarm is asked for this often while the core asks
STREAMING = (Request.NONE, *STANDING)  # the core's setpoint is flown


@dataclass(frozen=True, slots=True)
class LandOnUgvConfig:
    params: LandingParams
    deck_height_m: float = 0.39
    timeout_s: float = 180.0
    landed_timeout_s: float = 20.0  # after the core hands over: PX4's land detector and disarm
    frame_timeout_s: float = 1.0
    # the camera sending nothing this long fails the landing; shorter, it is a lost tag (the core
    # coasts, climbs, re-acquires): a stream that drops for a moment comes back
    camera_outage_s: float = 5.0
    precland: Px4Precland | None = None  # None: this project's offboard landing


@dataclass
class LandingResult:
    started_s: float
    ended_s: float = 0.0
    final_phase: Phase = Phase.SEARCH
    transitions: list[Transition] = field(default_factory=list)
    frames: int = 0
    observations: int = 0
    handed_over_s: float | None = None  # px4_precland: when PX4's precision landing took the descent
    targets_sent: int = 0  # ... and the LANDING_TARGETs it was sent


def ugv_report(uav: VehicleState, ugv: VehicleState, deck_height_m: float) -> UgvReport:
    """The UGV's GPS position as the top of its deck, in the UAV's local NED frame."""
    p = ugv.position
    n, e, d = local_ned_m(uav.origin, p.lat_deg, p.lon_deg, p.alt_amsl_m)
    return UgvReport(ugv.t_s, (n, e, d - deck_height_m), ugv.vel_ned_m_s)


def _tag_prediction(
    last: LandingOutput | None, report: UgvReport, uav_down_m: float, t_s: float, p: LandingParams
) -> TagPrediction | None:
    """Where the camera should find the tag: on the landing's converged track, within
    TRACK_PREDICTION_RADIUS_M, at the deck's height as the tag puts it (a UGV GPS jump or its
    altitude's error moves neither); else at the UGV's fresh reported deck, within
    ``tag_search_radius_m``; else nowhere in particular (None)."""
    est = last.estimate if last is not None else None
    if est is not None and est.converged:
        dt = t_s - est.t_s
        at = (est.pos_ne_m[0] + est.vel_ne_m_s[0] * dt, est.pos_ne_m[1] + est.vel_ne_m_s[1] * dt)
        down = uav_down_m + last.height_m if last.height_m is not None else report.deck_ned_m[2]
        return TagPrediction((*at, down), TRACK_PREDICTION_RADIUS_M)
    if t_s - report.t_s <= p.ugv_stale_s:  # stale, it points nowhere useful
        return TagPrediction(report.deck_ned_m, p.tag_search_radius_m)
    return None


def _core_state(st: VehicleState) -> UavState:
    tilt_deg = math.degrees(math.acos(min(math.cos(st.roll_rad) * math.cos(st.pitch_rad), 1.0)))
    landed = st.landed_state == "ON_GROUND"
    return UavState(st.t_s, st.pos_ned_m, st.vel_ned_m_s, st.yaw_rad, landed=landed, tilt_deg=tilt_deg)


class Disarming:
    """The core's DISARM or FORCE_DISARM, held tick by tick, as PX4 commands in the background while
    the setpoints stream on: at most one in flight, one every DISARM_RETRY_S while the request holds
    (a refusal or no answer is asked again), and none once it no longer holds (the one in flight is
    cancelled: a MAVLink command already sent cannot be called back, so each is sent only on a tick
    whose request holds). A takeover (the authority's TakenOver) ends the landing."""

    def __init__(self, uav: Vehicle, clock: Clock):
        self.uav, self.clock = uav, clock
        self._task: asyncio.Task | None = None
        self._asked: Request = Request.NONE
        self._next_s = -math.inf

    def tick(self, request: Request) -> None:
        if request is not self._asked:  # a change: the one in flight was for another request
            if self._task is not None:
                self._task.cancel()
            if request is Request.FORCE_DISARM:
                log.warning("on the deck long, level and with it, PX4 not sure it has landed: forced disarm")
                self._next_s = -math.inf  # at once; else no sooner than DISARM_RETRY_S after the last
            self._asked = request if request in STANDING else Request.NONE
        self._reap()
        if request not in STANDING:
            return
        if self._task is None and self.clock.now() >= self._next_s:
            self._next_s = self.clock.now() + DISARM_RETRY_S
            forced = request is Request.FORCE_DISARM
            self._task = asyncio.create_task(self.uav.force_disarm() if forced else self.uav.disarm())

    def _reap(self) -> None:
        if self._task is None or not self._task.done():
            return
        task, self._task = self._task, None
        err = None if task.cancelled() else task.exception()
        if isinstance(err, CommandRefused | LinkError):
            log.warning("on the deck: %s", err)
        elif err is not None:
            raise err

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                try:
                    await self._task
                except LanderError as err:  # the landing ends anyway: said, not raised over its own end
                    log.warning("on the deck: %s", err)
            self._task = None


async def land_on_ugv(
    uav: Vehicle,
    ugv: Vehicle,
    camera: FrameSource,
    vision: VisionPipeline,
    clock: Clock,
    cfg: LandOnUgvConfig,
    on_tick: Callable[[LandingOutput, LandingInputs], None] | None = None,
    on_phase: Callable[[Phase], None] = lambda phase: None,
) -> LandingResult:
    """``on_phase``: the phase once PX4's precision landing has the descent (px4_precland.py)."""
    core = LandingCore(cfg.params)
    result = LandingResult(started_s=clock.now())
    px4 = Px4Landing(uav, clock, cfg.precland, vision.poses) if cfg.precland is not None else None
    inbox: list[TagObservation] = []
    done = asyncio.Event()

    async def see() -> None:
        async with LocalTimeFrames(camera, uav.local_time) as frames:  # stamped on the state's clock
            last_frame_s = clock.now()  # the last live frame: not a stall, a frozen or a garbled one
            async for r in vision.results(frames, cfg.frame_timeout_s):
                if r.reason in NO_LIVE_FRAME:
                    silent_s = clock.now() - last_frame_s
                    if silent_s > cfg.camera_outage_s and core.phase is Phase.DONE:
                        log.warning(
                            "%s: no live frame for %.1f s, on the deck: on without it", camera.name, silent_s
                        )
                        continue
                    if silent_s > cfg.camera_outage_s:
                        raise FrameSourceError(
                            f"{camera.name}: no live frame for {silent_s:.1f} s ({r.reason})"
                        )
                    if r.reason == STALL_REASON:
                        log.warning("%s: no frame for %.1f s: on without the tag", camera.name, silent_s)
                        continue
                else:
                    last_frame_s = clock.now()
                result.frames += 1
                if r.observation is not None:
                    inbox.append(r.observation)
                    result.observations += 1
                    if px4 is not None:
                        await px4.send(r.observation)
                if done.is_set():
                    return

    def feed_vision(st: VehicleState, pose_ned_m, out: LandingOutput | None) -> UgvReport:
        """The camera's poses and where it should find the tag; the UGV's report, as the core reads it."""
        vision.poses.add(VehiclePose(st.t_s, st.roll_rad, st.pitch_rad, st.yaw_rad, pose_ned_m))
        report = ugv_report(st, ugv.state(), cfg.deck_height_m)
        vision.expect(_tag_prediction(out, report, pose_ned_m[2], st.t_s, cfg.params))  # None: anywhere
        return report

    def watched(st: VehicleState) -> UgvReport:
        """PX4 descending: its pose as it is (the core has stopped), the tag looked for by the UGV."""
        inbox.clear()  # the sightings went to PX4 as they came
        return feed_vision(st, st.pos_ned_m, None)

    disarming = Disarming(uav, clock)

    async def fly() -> None:
        ticker, stale = Ticker(clock), StaleWatch(uav, clock)
        deadline = clock.now() + cfg.timeout_s
        await start_offboard(uav, clock, uav.state().yaw_rad)
        out: LandingOutput | None = None
        while True:
            st = uav.state()
            if not st.armed:
                if core.phase in (Phase.TOUCHDOWN, Phase.DONE):  # within touchdown_height_m of the deck:
                    log.info("on the deck and disarmed")  # PX4's own land detector and auto-disarm, or ours
                    return
                raise ActionError(f"the UAV disarmed during the landing ({core.phase})")
            stale.check(st)
            uav_st = _core_state(st)
            report = feed_vision(st, core.pose_ned_m(uav_st), out)  # a late state dead-reckoned, as flown
            tags = tuple(inbox)
            inbox.clear()
            inputs = LandingInputs(uav_st, report, tags)
            out = core.step(inputs, st.t_s)
            if out.track_dropped:  # the camera's tracked region is on that marker: search afresh
                vision.detector.reset()
            in_time = clock.now() <= deadline
            if out.request in STREAMING and in_time:  # on the tick; the bookkeeping after it
                await uav.set_velocity_ned(out.vel_ned_m_s, out.yaw_rad)
            disarming.tick(out.request)
            if out.transition is not None:
                log.info("%s -> %s: %s", out.transition.old, out.transition.new, out.transition.reason)
            if on_tick is not None:
                on_tick(out, inputs)
            if px4 is not None and core.phase in (Phase.ESTIMATE, Phase.FOLLOW) and in_time:  # acquired
                await px4.watch(ugv, watched, cfg.params.touchdown_height_m, deadline, on_phase)
                return
            if out.request is Request.LAND:
                await uav.land()
                return
            if out.request is Request.HOLD:
                reason = core.transitions[-1].reason if core.transitions else "aborted"
                raise ActionError(f"landing aborted, holding at {out.height_m or 0:.1f} m: {reason}")
            if not in_time:
                raise ActionError(f"landing not finished within {cfg.timeout_s:.0f} s (phase {core.phase})")
            await ticker.wait()

    try:
        async with asyncio.TaskGroup() as tg:
            eyes = tg.create_task(see())
            try:
                await fly()
            finally:
                await disarming.close()
            done.set()
            eyes.cancel()
    except BaseExceptionGroup as eg:  # a task failed: stop, then the one error that says why
        await _stop_here(uav, core.phase)
        camera_failure = eg.subgroup(FrameSourceError)
        if camera_failure is not None:
            raise ActionError(f"camera failed during the landing: {first_error(camera_failure)}") from None
        failure = eg.subgroup(LanderError)
        if failure is not None:
            raise first_error(failure) from None
        raise
    except BaseException:  # cancelled (an interruption, Ctrl-C) or a timeout: stop, and let it through
        await _stop_here(uav, core.phase)
        raise
    finally:
        result.transitions = list(core.transitions)
        result.final_phase = core.phase
        if px4 is not None:
            result.handed_over_s, result.targets_sent = px4.handed_over_s, px4.sent
    await landed_and_disarmed(uav, clock, cfg.landed_timeout_s, "the landing to be detected")
    result.ended_s = clock.now()
    return result


async def _stop_here(uav: Vehicle, phase: Phase) -> None:
    """A zero-velocity setpoint, and the caller (the MissionManager) decides what comes next; not in
    the last centimetres (TOUCHDOWN, DONE), where it lands at once instead."""
    if phase not in (Phase.TOUCHDOWN, Phase.DONE):
        await zero_velocity(uav)
