"""The MissionManager: each robot's actions in order (both robots at once), with the emergency
behaviour on any failure, and the online commands (abort, emergency land, pause/resume, replace).

- An action that fails, times out or is interrupted ends the run: the emergency behaviour runs
  for every robot (the UAV: hold, then land, or return if the mission says so; the UGV: stop),
  and the result says why, with an outcome the CLI turns into an exit code.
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
from ..actions.flight import GotoParams, goto, hold, land, return_home, takeoff
from ..actions.land_on_ugv import LandingResult, LandOnUgvConfig, land_on_ugv, ugv_report
from ..actions.ugv import ugv_drive, ugv_goto
from ..clock import Clock
from ..errors import LanderError, first_error
from ..landing.core import UgvReport
from ..vehicle.geo import home_down_m, local_ned_m
from ..vehicle.interface import Vehicle, VehicleState
from ..vision.frames import FrameSource
from ..vision.pipeline import VisionPipeline
from . import schema as s

log = logging.getLogger(__name__)

EMERGENCY_HOLD_S = 1.0
EMERGENCY_LAND_TIMEOUT_S = 90.0


class Outcome(enum.StrEnum):
    COMPLETED = "completed"
    FAILED = "failed"  # an action failed or timed out
    ABORTED = "aborted"  # by an online command
    INTERRUPTED = "interrupted"  # Ctrl-C / SIGTERM


@dataclass
class MissionResult:
    outcome: Outcome = Outcome.COMPLETED
    reason: str = ""
    done: list[str] = field(default_factory=list)  # "uav: takeoff", ... in completion order
    landing: LandingResult | None = None


@dataclass(frozen=True, slots=True)
class Vision:
    """What land_on_ugv needs besides the vehicles: the camera and the marker pipeline."""

    camera: FrameSource
    pipeline: VisionPipeline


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
        self.vehicles = vehicles
        self.clock = clock
        self.vision = vision
        self.on_tick = on_tick
        self.on_action = on_action
        self.on_state = on_state
        self._in_emergency = False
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
        if name in ("abort", "land"):
            why = "aborted by command" if name == "abort" else "emergency land by command"
            self._stop = (Outcome.ABORTED, why, "land" if name == "land" else "emergency")
            self._interrupt()
            self._running.set()
            self._changed.set()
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
            self._queues = {"uav": deque(mission.uav.actions), "ugv": deque(mission.ugv.actions)}
            ugv = self.mission.ugv.model_copy(update={"actions": mission.ugv.actions})
            self.mission = self.mission.model_copy(update={"landing": mission.landing, "ugv": ugv})
            self._interrupt()
            self._changed.set()  # a robot whose own list had finished gets the new one too
            n = len(mission.uav.actions) + len(mission.ugv.actions)
            return f"replaced the remaining actions with {n} from {mission.name!r}"
        raise LanderError(f"unknown command {name!r}")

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
        ticker, deck_m = Ticker(self.clock), self.mission.ugv.deck_height_m
        uav, ugv = self.vehicles["uav"], self.vehicles.get("ugv")
        while True:
            doing = "emergency" if self._in_emergency else self._doing("uav")
            if doing == "land_on_ugv":  # it reports its own ticks: sleep until it has ended
                await asyncio.wait([self._current["uav"]])
            else:
                with contextlib.suppress(LanderError):
                    st = uav.state()
                    report = ugv_report(st, ugv.state(), deck_m) if ugv is not None else None
                    sp = uav.last_velocity_ned_m_s if st.flight_mode == "OFFBOARD" else None
                    self.on_state(doing, st, report, sp)
            await ticker.wait()

    async def _run(self) -> MissionResult:
        try:
            async with asyncio.TaskGroup() as tg:
                for robot in ("uav", "ugv"):
                    tg.create_task(self._robot(robot))
        except asyncio.CancelledError:
            self.result.outcome, self.result.reason = Outcome.INTERRUPTED, "interrupted (Ctrl-C or SIGTERM)"
            log.warning("interrupted: stopping offboard and landing")
            await asyncio.shield(self._emergency("emergency", wait=False))
            raise
        except BaseExceptionGroup as eg:
            failures = eg.subgroup(LanderError)
            if failures is None:
                raise
            err = first_error(failures)
            self.result.outcome, self.result.reason = Outcome.FAILED, str(err)
            log.error("mission failed: %s", err)
            await self._emergency("emergency")
            return self.result
        if self._stop is not None:
            self.result.outcome, self.result.reason, how = self._stop
            await self._emergency(how)
        return self.result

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
                if self._stop is None:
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
            case s.Land():
                await land(v, clock, t)
            case s.Return():
                await return_home(v, clock, t)
            case s.LandOnUgv():
                if self.vision is None:
                    raise LanderError("land_on_ugv needs a camera: give uav.camera or --camera")
                cfg = LandOnUgvConfig(self.mission.landing.params(), self.mission.ugv.deck_height_m, t)
                ugv = self.vehicles.get("ugv")
                if ugv is None:
                    raise LanderError("land_on_ugv needs the UGV's link: give ugv.connection or --ugv")
                vis = self.vision
                self.result.landing = await land_on_ugv(
                    v, ugv, vis.camera, vis.pipeline, clock, cfg, self.on_tick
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

    # -- safety -----------------------------------------------------------------------------------
    async def _stand_still(self, robot: str) -> None:
        """After an interruption: the UAV holds where it is (if flying), the UGV stops."""
        v = self.vehicles[robot]
        with contextlib.suppress(LanderError):
            st = v.state()
            if robot == "ugv" or st.in_air:
                await v.hold()

    async def _emergency(self, how: str, wait: bool = True) -> None:
        """The UGV stops; the UAV, if flying: hold then land (or return), or land at once.
        ``wait``: until it is on the ground (not on Ctrl-C: PX4 lands it by itself)."""
        self._in_emergency = True
        uav, ugv = self.vehicles["uav"], self.vehicles.get("ugv")
        with contextlib.suppress(LanderError):
            if ugv is not None and (self.mission.ugv.actions or "ugv" in self._current):
                await ugv.hold()
        try:
            if not uav.state().in_air:
                return
            if how == "land":
                await uav.land()
            elif self.mission.uav.emergency == "return":
                await uav.return_to_launch()
            else:
                await uav.hold()
                await self.clock.sleep_until(self.clock.now() + EMERGENCY_HOLD_S)
                await uav.land()
            log.warning(
                "emergency: the UAV is %s",
                "returning" if self.mission.uav.emergency == "return" else "landing",
            )
            if wait:
                await _until_landed(uav, self.clock)  # through a telemetry outage if need be
                await landed_and_disarmed(uav, self.clock, EMERGENCY_LAND_TIMEOUT_S, "the emergency landing")
        except LanderError as err:
            log.error("emergency behaviour failed: %s", err)
            self.result.reason += f"; and the emergency behaviour failed: {err}"


async def _until_landed(uav: Vehicle, clock: Clock) -> None:
    deadline = clock.now() + EMERGENCY_LAND_TIMEOUT_S
    while clock.now() < deadline:
        st = uav.state()
        if not st.in_air or not st.armed or not math.isfinite(st.pos_ned_m[2]):
            return
        await clock.sleep_until(clock.now() + 0.1)
    raise LanderError(f"the UAV did not land within {EMERGENCY_LAND_TIMEOUT_S:.0f} s")
