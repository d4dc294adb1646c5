"""The MissionManager: each robot's actions in order (both robots at once), with the emergency
behaviour on any failure, and the online commands (abort, emergency land, pause/resume, replace).

- An action that fails, times out or is interrupted ends the run: the emergency behaviour runs
  (``emergency``: the UAV first, made safe; then the UGV stops), and the result says why and what
  the emergency sent, with an outcome the CLI turns into an exit code.
- The pilot always wins: every vehicle is a ``GuardedVehicle``; once anyone else changes its mode
  (a ground station, the RC, a PX4 failsafe), the app sends it nothing more, and the run ends at
  once (``Outcome.TAKEN_OVER``), the emergency behaviour skipping that vehicle.
- Ctrl-C and SIGTERM (``interrupt``) end the run through the same emergency, without waiting for
  the touchdown; once the emergency runs nothing cuts it short.
- ``pause`` interrupts the current actions (the UAV holds, the UGV stops); ``resume`` runs the
  interrupted actions again from their start. ``replace`` interrupts the same way and then runs
  the new mission's actions instead of what was left, for both robots (a robot whose own list had
  finished waits for the other, so it takes new actions too).
The same code runs for ``fly`` (MAVSDK vehicles, real time) and ``trial`` (in-process, lockstep).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from ..actions.common import Ticker, landed_and_disarmed
from ..actions.flight import GotoParams, goto, hold, land, return_home, takeoff, velocity_steps
from ..actions.land_on_ugv import LandingResult, LandOnUgvConfig, Px4Precland, land_on_ugv, ugv_report
from ..actions.ugv import ugv_drive, ugv_goto
from ..clock import Clock
from ..errors import LanderError, TakenOver, first_error
from ..landing.core import LandingInputs, LandingOutput, Phase, Request, UgvReport
from ..preflight import Needs
from ..vehicle.authority import GuardedVehicle
from ..vehicle.geo import home_down_m, local_ned_m
from ..vehicle.interface import Vehicle, VehicleState
from ..vehicle.landing_target import TargetForm
from ..vision.frames import FrameSource
from ..vision.pipeline import VisionPipeline
from . import schema as s
from .emergency import (
    Aside,
    Report,
    clear_of_ugv,
    halt,
    make_uav_safe,
    stop_ugv,
    ugv_seen_by_camera,
    ugv_seen_by_gps,
)

log = logging.getLogger(__name__)

EMERGENCY_LAND_TIMEOUT_S = 90.0
DECK_SEEN_MAX_AGE_S = 2.0  # the landing's view of the deck, this recent, places the UGV for the emergency
TAKEOVER_POLL_S = 0.05  # how often every vehicle's mode is looked at, whatever the actions do


class Outcome(enum.StrEnum):
    COMPLETED = "completed"
    FAILED = "failed"  # an action failed or timed out
    ABORTED = "aborted"  # by an online command
    INTERRUPTED = "interrupted"  # Ctrl-C / SIGTERM
    TAKEN_OVER = "taken over"  # someone else changed a vehicle's mode: the app let go of it


@dataclass
class MissionResult:
    outcome: Outcome = Outcome.COMPLETED
    reason: str = ""
    done: list[str] = field(default_factory=list)  # "uav: takeoff", ... in completion order
    emergency: list[str] = field(default_factory=list)  # what the emergency sent, and the answers
    landing: LandingResult | None = None


@dataclass(frozen=True, slots=True)
class Vision:
    """What land_on_ugv needs besides the vehicles: the camera and the marker pipeline."""

    camera: FrameSource
    pipeline: VisionPipeline


def px4_precland(m: s.Mission) -> Px4Precland | None:
    """The mission's px4_precland strategy, or None (the offboard landing)."""
    if m.landing.strategy != "px4_precland":
        return None
    form, rest_m = TargetForm(m.landing.target_form), m.landing.params().rest_height_m
    return Px4Precland(form, m.marker.size_m, m.uav.camera.mount_offset_m, m.ugv.deck_radius_m, rest_m)


class MissionManager:
    def __init__(
        self,
        mission: s.Mission,
        vehicles: dict[str, Vehicle],
        clock: Clock,
        vision: Vision | None = None,
        on_tick: Callable | None = None,
        on_action: Callable[[str, object], None] | None = None,
        on_state: Callable[[str, VehicleState, UgvReport | None, tuple | None], None] | None = None,
    ):
        """``on_tick``: every tick of the landing (its output and inputs); ``on_state``: every
        control tick outside it (the UAV's activity, its state, the UGV's report, the velocity
        setpoint it flies in OFFBOARD), for the log."""
        self.mission = mission
        self.vehicles = {name: GuardedVehicle(v, clock) for name, v in vehicles.items()}
        self.clock = clock
        self.vision = vision
        self.on_tick = on_tick
        self.on_action = on_action
        self.on_state = on_state
        self._in_emergency = False
        self._landing_phase: Phase | None = None  # the landing's latest phase, while it runs
        self._landing_out: LandingOutput | None = None  # and its latest output
        self._tag_seen_s: float | None = None  # when (the app's clock) it last had a fresh tag
        self._handed_over = asyncio.Event()  # the landing handed over to PX4's Land, unlogged by it
        self._landing_wait: asyncio.Task | None = None  # the emergency waiting for the touchdown
        self.result = MissionResult()
        self._queues = {"uav": deque(mission.uav.actions), "ugv": deque(mission.ugv.actions)}
        self._current: dict[str, asyncio.Task] = {}
        self._running = asyncio.Event()
        self._running.set()
        self._changed = asyncio.Event()  # a replace or a stop: robots waiting for work look again
        self._stop: tuple[Outcome, str, str] | None = None  # (outcome, reason, "land" | emergency)

    # -- online commands (called from the command channel; they never block) -------------------
    def command(self, name: str, mission: s.Mission | None = None) -> str:
        if self._stop is not None:
            raise LanderError(f"the mission is already ending ({self._stop[1]})")
        if self._in_emergency:
            raise LanderError(f"the mission is already ending: the emergency runs ({self.result.reason})")
        if name in ("abort", "land"):
            why = "aborted by command" if name == "abort" else "emergency land by command"
            self._end(Outcome.ABORTED, why, "land" if name == "land" else "emergency")
            return why
        if name == "pause":
            if not self._running.is_set():
                raise LanderError("already paused")
            self._running.clear()
            self._interrupt()
            return "paused: the UAV holds, the UGV stops; 'resume' runs the interrupted actions again"
        if name == "resume":
            if self._running.is_set():
                raise LanderError("not paused")
            self._running.set()
            return "resumed"
        if name == "replace":
            if mission is None:
                raise LanderError("replace needs a mission")
            beyond = Needs.of(mission).beyond(Needs.of(self.mission))
            if beyond:  # PX4's parameters were checked before arming for the mission flown
                raise LanderError(f"replace refused: {mission.name!r} asks what the preflight did not check "
                                  f"({'; '.join(beyond)}): land, and fly it anew")  # fmt: skip
            self.mission = replaced(self.mission, mission)
            self._queues = {"uav": deque(mission.uav.actions), "ugv": deque(mission.ugv.actions)}
            self._interrupt()
            self._changed.set()  # a robot whose own list had finished gets the new one too
            n = len(mission.uav.actions) + len(mission.ugv.actions)
            return (
                f"replaced the remaining actions with {n} from {mission.name!r}, with its landing, "
                "emergency and deck height (the links and the camera URL stay those of this flight)"
            )
        raise LanderError(f"unknown command {name!r}")

    def interrupt(self) -> None:
        """Ctrl-C or SIGTERM: end the run through the emergency, without waiting for the touchdown.
        Once the run is ending, its emergency completes: a further one only stops the wait for the
        touchdown (PX4 finishes the landing it was given)."""
        if self._stop is None and not self._in_emergency:
            self._end(Outcome.INTERRUPTED, "interrupted (Ctrl-C or SIGTERM)", "interrupt")
            return
        if self._landing_wait is not None and not self._landing_wait.done():
            self._landing_wait.cancel()
            return
        log.warning("already ending: the emergency behaviour completes first (it has timeouts)")

    def status(self) -> str:
        parts = []
        for robot, queue in self._queues.items():
            busy = robot in self._current
            parts.append(f"{robot}: {self._doing(robot)}, {max(len(queue) - busy, 0)} more")
        state = "paused" if not self._running.is_set() else "ending" if self._stop else "running"
        return f"{state}; " + "; ".join(parts)

    def _doing(self, robot: str) -> str:
        """The action the robot is running, or idle."""
        queue = self._queues[robot]
        return queue[0].action if robot in self._current and queue else "idle"

    def _end(self, outcome: Outcome, reason: str, how: str) -> None:
        """End the run: the current actions are interrupted, waiting robots let go, and ``_run`` runs
        the emergency ``how`` ("land", "emergency", "interrupt" or "takeover")."""
        self._stop = (outcome, reason, how)
        self._interrupt()
        self._running.set()
        self._changed.set()

    def _interrupt(self) -> None:
        for task in self._current.values():
            task.cancel(msg="interrupted")

    # -- running ----------------------------------------------------------------------------------
    async def run(self) -> MissionResult:
        recorder = asyncio.create_task(self._record()) if self.on_state is not None else None
        try:
            return await self._run()
        finally:
            if recorder is not None:
                recorder.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await recorder

    async def _record(self) -> None:
        """Every control tick outside the landing (which reports its own): the states, to on_state."""
        ticker = Ticker(self.clock)
        uav, ugv = self.vehicles["uav"], self.vehicles.get("ugv")
        while True:
            doing = "emergency" if self._in_emergency else self._doing("uav")
            if doing == "land_on_ugv" and not self._handed_over.is_set():
                # it reports its own ticks until it hands over to PX4: sleep until then
                handed = asyncio.create_task(self._handed_over.wait())
                await asyncio.wait([self._current["uav"], handed], return_when=asyncio.FIRST_COMPLETED)
                handed.cancel()
            else:
                if doing == "land_on_ugv":  # handed over to PX4's Land, or its precision landing
                    doing = (
                        "px4_precland"
                        if self.mission.landing.strategy == "px4_precland"
                        else Phase.DONE.value
                    )
                with contextlib.suppress(LanderError):
                    st = uav.state()
                    deck_m = self.mission.ugv.deck_height_m  # a replace may change it
                    report = ugv_report(st, ugv.state(), deck_m) if ugv is not None else None
                    sp = uav.last_velocity_ned_m_s if st.flight_mode == "OFFBOARD" else None
                    self.on_state(doing, st, report, sp)
            await ticker.wait()

    async def _run(self) -> MissionResult:
        watcher = asyncio.create_task(self._watch_authority())
        try:
            async with asyncio.TaskGroup() as tg:
                for robot in ("uav", "ugv"):
                    tg.create_task(self._robot(robot))
        except asyncio.CancelledError:  # the caller cancelled the run itself
            self.result.outcome, self.result.reason = Outcome.INTERRUPTED, "cancelled"
            log.warning("cancelled: making the vehicles safe")
            await asyncio.shield(self._emergency("interrupt"))
            raise
        except BaseExceptionGroup as eg:
            failures = eg.subgroup(LanderError)
            if failures is None:  # a bug or a library's own error: the vehicles are made safe all the same
                bug = first_error(eg)
                self.result.outcome, self.result.reason = Outcome.FAILED, f"internal error: {bug!r}"
                log.error("mission failed on an unexpected error: %r", bug)
                await self._emergency("emergency")
                raise
            err = first_error(failures)
            self.result.outcome, self.result.reason = Outcome.FAILED, str(err)
            if not isinstance(err, TakenOver):
                log.error("mission failed: %s", err)
            await self._emergency("emergency")
        else:
            if self._stop is not None:
                self.result.outcome, self.result.reason, how = self._stop
                await self._emergency(how)
        finally:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
        takeovers = [str(v.taken_over) for v in self.vehicles.values() if v.taken_over is not None]
        if takeovers:  # the pilot always wins, whatever else went on
            r = self.result
            earlier = r.reason if r.outcome in (Outcome.FAILED, Outcome.ABORTED, Outcome.INTERRUPTED) else ""
            if "taken over" not in earlier:
                takeovers += [f"before that: {earlier}"] if earlier else []
            r.outcome, r.reason = Outcome.TAKEN_OVER, "; ".join(takeovers)
        return self.result

    async def _watch_authority(self) -> None:
        """Whatever the actions are doing: a vehicle that someone else took over ends the run."""
        while True:
            for v in self.vehicles.values():
                with contextlib.suppress(LanderError):
                    v.state()  # the guard looks at the mode
                if v.taken_over is not None and self._stop is None and not self._in_emergency:
                    self._end(Outcome.TAKEN_OVER, str(v.taken_over), "takeover")
            await self.clock.sleep_until(self.clock.now() + TAKEOVER_POLL_S)

    async def _robot(self, robot: str) -> None:
        while self._stop is None:
            if not self._queues[robot]:  # done; but a replace may bring more while the other runs
                if not self._current and not any(self._queues.values()):
                    self._changed.set()  # the whole mission is done: the other robot sees it too
                    return
                self._changed.clear()
                await self._changed.wait()
                continue
            await self._running.wait()  # paused: wait for resume (or an abort, which sets it too)
            if self._stop is not None:
                return
            act = self._queues[robot][0]
            if robot == "uav":
                self._landing_phase = self._landing_out = self._tag_seen_s = (
                    None  # an earlier landing is past
                )
                self._handed_over.clear()
            if self.on_action is not None:
                self.on_action(robot, act)
            task = asyncio.create_task(self._timed(robot, act), name=f"{robot} {act.action}")
            self._current[robot] = task
            try:
                await task
            except asyncio.CancelledError:
                if asyncio.current_task().cancelling():  # the run itself is being cancelled
                    task.cancel()
                    raise
                log.info("%s: %s interrupted", robot, act.action)
                if self._stop is None:  # paused or replaced (an ending run keeps the phase for its emergency)
                    await self._stand_still(robot)
                continue  # paused: run it again on resume; replaced: the queue is new
            finally:
                self._current.pop(robot, None)
            if self._queues[robot] and self._queues[robot][0] is act:
                self._queues[robot].popleft()
            self.result.done.append(f"{robot}: {act.action}")

    async def _timed(self, robot: str, act) -> None:
        try:
            async with asyncio.timeout(act.timeout_s):
                await self._act(robot, act)
        except TimeoutError:
            raise s.MissionError(
                f"{robot}: {act.action} took longer than its timeout ({act.timeout_s:.0f} s = "
                f"expected_s {act.expected_s:g} x {s.TIMEOUT_MARGIN} + {s.TIMEOUT_EXTRA_S:.0f} s)"
            ) from None

    async def _act(self, robot: str, act) -> None:
        v, clock, t = self.vehicles[robot], self.clock, act.timeout_s
        match act:
            case s.Takeoff():
                await takeoff(v, clock, act.altitude_m, t)
            case s.Goto():
                await goto(v, clock, self._goto_target(v, act), t, GotoParams(speed_m_s=act.speed_m_s))
            case s.Hold():
                await hold(v, clock, act.duration_s)
            case s.Velocity():
                steps = [((st.north_m_s, st.east_m_s, -st.up_m_s), st.duration_s) for st in act.steps]
                await velocity_steps(v, clock, steps, (act.min_altitude_m, act.max_altitude_m))
            case s.Land():
                await land(v, clock, t)
            case s.Return():
                await return_home(v, clock, t)
            case s.LandOnUgv():
                if self.vision is None:
                    raise LanderError("land_on_ugv needs a camera: give uav.camera or --camera")
                m = self.mission
                cfg = LandOnUgvConfig(m.landing.params(), m.ugv.deck_height_m, t, precland=px4_precland(m))
                ugv = self.vehicles.get("ugv")
                if ugv is None:
                    raise LanderError("land_on_ugv needs the UGV's link: give ugv.connection or --ugv")
                vis = self.vision
                self.result.landing = await land_on_ugv(
                    v, ugv, vis.camera, vis.pipeline, clock, cfg, self._landing_tick, self._px4_landing_phase
                )
            case s.UgvDrive():
                await ugv_drive(v, clock, act.speed_m_s, act.heading_deg, act.duration_s)
            case s.UgvGoto():
                await ugv_goto(v, clock, (act.north_m, act.east_m), act.speed_m_s, t)

    @staticmethod
    def _goto_target(v: Vehicle, act: s.Goto) -> tuple[float, float, float]:
        """Local NED: north and east in the local frame, the altitude above home (as takeoff's)."""
        st = v.state()
        down = home_down_m(st.origin, st.home) - act.altitude_m
        if act.north_m is not None:
            return act.north_m, act.east_m, down
        n, e, _ = local_ned_m(st.origin, act.lat_deg, act.lon_deg, st.origin.alt_amsl_m)
        return n, e, down

    def _landing_tick(self, out: LandingOutput, inputs: LandingInputs) -> None:
        self._landing_phase = out.phase  # the emergency never holds once the landing touched down
        self._landing_out = out  # and moves aside of the deck as it saw it last
        if out.tag_fresh:
            self._tag_seen_s = self.clock.now()
        if out.request is Request.LAND:  # on the deck it streams (and logs) on till PX4 disarms
            self._handed_over.set()
        if self.on_tick is not None:
            self.on_tick(out, inputs)

    def _px4_landing_phase(self, phase: Phase) -> None:
        """PX4's precision landing has the descent: its phase for the emergency (TOUCHDOWN: land at
        once, never Hold over the deck), the states logged on (the landing's ticks have stopped)."""
        self._landing_phase = phase
        self._handed_over.set()
        self._tag_seen_s = None  # the core's last view of the deck is past: the emergency places it by GPS

    # -- safety -----------------------------------------------------------------------------------
    async def _stand_still(self, robot: str) -> None:
        """After a pause or a replace: the UAV holds where it is (if flying; in the landing's last
        centimetres it lands instead: never Hold on a deck), the UGV stops."""
        v = self.vehicles[robot]
        with contextlib.suppress(LanderError):
            if robot == "uav" and self._landing_phase in (Phase.TOUCHDOWN, Phase.DONE):
                log.warning("uav: interrupted in the landing's last centimetres: landing, not holding")
                await v.land()
            elif robot == "ugv" or v.state().in_air:
                await halt(v, Report())

    async def _emergency(self, how: str) -> None:
        """The UAV made safe first (``emergency.make_uav_safe``), then the UGV stopped; the result's
        reason gets what was sent. ``how``: "land" (at once), "interrupt" (no wait for the
        touchdown), "takeover" or "emergency"."""
        self._in_emergency = True
        uav, ugv = self.vehicles["uav"], self.vehicles.get("ugv")
        report = Report()
        phase = self._landing_phase
        landing = await make_uav_safe(
            uav, self.clock, report,
            land_now=how == "land" or phase is Phase.TOUCHDOWN,
            prefer_return=self.mission.uav.emergency == "return",
            on_deck=phase is Phase.DONE,
            clear_to=self._aside(uav, ugv),
        )  # fmt: skip
        await stop_ugv(ugv, report)
        if landing and how in ("emergency", "land"):
            self._landing_wait = asyncio.create_task(self._until_down(uav))
            try:
                await self._landing_wait
            except asyncio.CancelledError:
                if asyncio.current_task().cancelling():
                    raise
                report.append("stopped waiting for the touchdown (Ctrl-C): PX4 goes on landing")
            except LanderError as err:
                report.append(f"the landing was not seen to end: {err}")
        log.warning("emergency: %s", "; ".join(report) or "nothing to do")
        self.result.emergency = list(report)

    def _aside(self, uav: GuardedVehicle, ugv: GuardedVehicle | None) -> Aside | None:
        """Where the emergency moves the UAV before it lands, if it is over, near or ahead of the UGV:
        placed by the landing's view of the deck if it saw the tag in the last DECK_SEEN_MAX_AGE_S
        (on the app's clock: the camera places it to centimetres), else by both vehicles' last
        position reports (stale or not; their GPS errors: metres)."""
        if ugv is None:
            return None
        m = self.mission.ugv
        with contextlib.suppress(LanderError):  # no UGV position ever: nothing to move aside of
            st = uav.state()
            seen = ugv_seen_by_gps(st, ugv.state(), m.deck_height_m, stops=ugv.in_command)
            out, tag_s = self._landing_out, self._tag_seen_s
            fresh = tag_s is not None and self.clock.now() - tag_s <= DECK_SEEN_MAX_AGE_S
            if fresh and out is not None and out.error_ne_m is not None:
                seen = ugv_seen_by_camera(seen, st, out)
            return clear_of_ugv(st, seen, m.clearance_m)
        return None

    async def _until_down(self, uav: GuardedVehicle) -> None:
        """On the ground and disarmed (through a telemetry outage if need be), or let go of."""
        deadline = self.clock.now() + EMERGENCY_LAND_TIMEOUT_S
        while self.clock.now() < deadline:
            st = uav.state()
            if uav.taken_over is not None:
                return
            if not st.in_air or not st.armed or not math.isfinite(st.pos_ned_m[2]):
                await landed_and_disarmed(uav, self.clock, EMERGENCY_LAND_TIMEOUT_S, "the emergency landing")
                return
            await self.clock.sleep_until(self.clock.now() + 0.1)
        raise LanderError(f"the UAV did not land within {EMERGENCY_LAND_TIMEOUT_S:.0f} s")


def replaced(running: s.Mission, new: s.Mission) -> s.Mission:
    """The running mission with what ``new`` may change in flight: its landing (not its strategy),
    the UAV's emergency and the UGV's deck height (its actions are queued by the caller). The marker
    and the camera's geometry cannot change in flight (the vision pipeline is built for them):
    LanderError naming them. The links and the camera's URL are the flight's own (the command
    line's), whatever ``new`` says."""
    how = ("strategy", "target_form", "px4_params")
    if any(getattr(new.landing, k) != getattr(running.landing, k) for k in how):
        raise LanderError(
            "replace refused: landing.strategy, target_form and px4_params cannot change in flight "
            "(PX4's parameters are set before arming)"
        )
    if new.marker != running.marker:
        raise LanderError("replace refused: the marker cannot change in flight (land, then fly the new file)")
    link_free = {"url"}
    if new.uav.camera.model_dump(exclude=link_free) != running.uav.camera.model_dump(exclude=link_free):
        raise LanderError(
            "replace refused: uav.camera (its calibration, size, field of view, latency or mounting) "
            "cannot change in flight (land, then fly the new file)"
        )
    uav = running.uav.model_copy(update={"emergency": new.uav.emergency, "actions": new.uav.actions})
    ugv = running.ugv.model_copy(
        update={
            "deck_height_m": new.ugv.deck_height_m,
            "clearance_m": new.ugv.clearance_m,
            "deck_radius_m": new.ugv.deck_radius_m,
            "actions": new.ugv.actions,
        }
    )
    return running.model_copy(update={"name": new.name, "landing": new.landing, "uav": uav, "ugv": ugv})
