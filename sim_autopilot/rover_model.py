"""PX4's behaviour for a ground rover: arming, HOLD / MISSION / OFFBOARD, the offboard-loss
failsafe, and setpoint handling as a PX4 differential rover accepts it. No MAVLink in it.

A scripted UGV (world file ``ugv.motion``) runs its script in AUTO.MISSION, as if it were a
mission; a client that takes it over in OFFBOARD drives it with velocity or position setpoints.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from .estimator_error import EstimatorError
from .modes import CommandResult, FlightMode, LandedState, Severity, StatusText
from .params import Params
from .px4_model import OFFBOARD_SIGNAL_TIMEOUT_S, EstimatedState
from .rotation import wrap_pi
from .setpoints import OffboardSetpoint, SetpointFrame
from .ugv import DriveCommand, ScriptRunner, UgvBody

HEADING_GAIN = 2.0  # yaw rate per rad of heading error
POSITION_GAIN = 0.5  # speed per m of distance to a position setpoint
ARRIVED_M = 0.3


class Px4Rover:
    def __init__(
        self,
        body: UgvBody,
        params: Params,
        estimator_error: EstimatorError,
        script: ScriptRunner | None,
        ready_after_s: float = 3.7,
        vel_noise: tuple[float, np.random.Generator] | None = None,  # white on each velocity: sigma, rng
    ):
        self.body = body
        self.params = params
        self.estimator_error = estimator_error
        self.vel_noise = vel_noise
        self.script = script
        self.ready_after_s = ready_after_s
        self.outbox: deque[StatusText] = deque(maxlen=64)
        self.armed = False
        self.mode = FlightMode.HOLD
        self.failsafe = False
        self.script_started = False
        self.origin_ned_m = np.array([body.north_m, body.east_m, 0.0])  # its local frame's origin
        self.home_ned_m = np.zeros(3)
        self.drive = DriveCommand(0.0, 0.0)
        self.report_offset_ne_m = (0.0, 0.0)  # faults: a GPS jump, a reset of its frame
        self.turn_rad_s = 0.0  # faults: a turn on top of what it drives
        self._brake_m_s2: float | None = None  # faults: braking to a standstill, for good
        self._t = 0.0
        self._sp: OffboardSetpoint | None = None
        self._sp_last_s = -math.inf
        self._goto: OffboardSetpoint | None = None
        self.est = self._estimate()

    nav_mode = property(lambda self: FlightMode.HOLD if self.failsafe else self.mode)
    # PX4's rover land detector: landed only while disarmed (src/modules/land_detector/RoverLandDetector.cpp)
    landed_state = property(lambda self: LandedState.IN_AIR if self.armed else LandedState.ON_GROUND)
    landed = property(lambda self: True)

    def preflight_ok(self) -> bool:
        return self._t >= self.ready_after_s

    def _say(self, severity: Severity, text: str) -> None:
        self.outbox.append(StatusText(severity, text))

    # -- commands -----------------------------------------------------------------------------
    def arm(self) -> CommandResult:
        if not self.preflight_ok():
            self._say(Severity.CRITICAL, "Arming denied: Resolve system health failures first")
            return CommandResult.TEMPORARILY_REJECTED
        if not self.armed:
            self.armed = True
            self.home_ned_m = self.est.pos_ned_m.copy()  # PX4 sets home on arming, where it is
            self._say(Severity.INFO, "Armed by external command")
        return CommandResult.ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        if self.armed:
            self.armed = False
            self._say(Severity.INFO, "Disarmed by external command")
        return CommandResult.ACCEPTED

    def takeoff(self, *_args, **_kwargs) -> CommandResult:
        return CommandResult.UNSUPPORTED

    land = return_to_launch = takeoff

    def goto(self, target_ned_m, yaw_rad: float = math.nan) -> CommandResult:
        """DO_REPOSITION: drive to a point and stop there (in HOLD, as a PX4 rover does)."""
        self._goto = OffboardSetpoint(SetpointFrame.LOCAL_NED, pos_m=tuple(target_ned_m))
        self.failsafe = False
        self.mode = FlightMode.HOLD
        return CommandResult.ACCEPTED

    def set_mode(self, mode: FlightMode) -> CommandResult:
        if mode is FlightMode.OFFBOARD and not self._signal_ok():
            self._say(Severity.CRITICAL, "Switching to Offboard is currently not available")
            return CommandResult.TEMPORARILY_REJECTED
        if mode is FlightMode.MISSION and self.script is None:
            self._say(Severity.CRITICAL, "Switching to Mission is currently not available")
            return CommandResult.TEMPORARILY_REJECTED
        if mode not in (FlightMode.OFFBOARD, FlightMode.MISSION, FlightMode.HOLD):
            self._say(Severity.CRITICAL, f"Switching to {mode.value} is currently not available")
            return CommandResult.TEMPORARILY_REJECTED
        self.failsafe = False
        self.mode = mode
        self._goto = None
        return CommandResult.ACCEPTED

    def start_script(self) -> None:
        """The world's start trigger fired: the driver arms and starts the scripted motion."""
        if self.script is None or self.script_started:
            return
        self.script_started = True
        self.armed = True
        self.mode = FlightMode.MISSION
        self._say(Severity.INFO, "Mission started")

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        if sp.has_any():
            self._sp = sp
            self._sp_last_s = self._t

    def _signal_ok(self) -> bool:
        return self._t - self._sp_last_s <= OFFBOARD_SIGNAL_TIMEOUT_S

    # -- the control tick ---------------------------------------------------------------------
    def _estimate(self) -> EstimatedState:
        b = self.body
        en, ee, ed, evn, eve, _ = self.estimator_error.error.tolist()  # its GPS altitude off too
        on, oe, od = self.origin_ned_m.tolist()
        vn, ve, _ = b.vel_ned_m_s
        if self.vel_noise is not None and self.vel_noise[0] > 0:
            wn, we = self.vel_noise[1].normal(0.0, self.vel_noise[0], 2)
            vn, ve = vn + wn, ve + we
        return EstimatedState(
            pos_ned_m=np.array(
                (
                    b.north_m - on + en + self.report_offset_ne_m[0],
                    b.east_m - oe + ee + self.report_offset_ne_m[1],
                    -od + ed,
                )
            ),
            vel_ned_m_s=np.array((vn + evn, ve + eve, 0.0)),
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=b.heading_rad,
            rate_body_rad_s=np.array([0.0, 0.0, b.yaw_rate_rad_s]),
            dist_bottom_m=0.0,
        )

    def control_step(self, t_s: float, dt: float) -> None:
        self._t = t_s
        self.estimator_error.step(dt)
        self.est = self._estimate()
        lost = self.mode is FlightMode.OFFBOARD and t_s - self._sp_last_s > self.params["COM_OF_LOSS_T"]
        if lost and not self.failsafe:
            self.failsafe = True
            self._say(Severity.CRITICAL, "Failsafe activated")
        elif self.failsafe and not lost:  # setpoints back: PX4's mode fallback clears (px4_model.py)
            self.failsafe = False
        self.drive = self._drive_command(t_s)
        if self._brake_m_s2 is not None:
            self.drive = DriveCommand(0.0, 0.0, brake_m_s2=self._brake_m_s2)  # straight, to a standstill
        if self.turn_rad_s:
            self.drive = replace(self.drive, yaw_rate_rad_s=self.drive.yaw_rate_rad_s + self.turn_rad_s)

    def brake(self, decel_m_s2: float) -> None:
        """A fault: the UGV brakes to a standstill at ``decel_m_s2`` (beyond its drive's own limit)."""
        self._brake_m_s2 = decel_m_s2

    def _drive_command(self, t_s: float) -> DriveCommand:
        if not self.armed:
            return DriveCommand(0.0, 0.0)
        mode = self.nav_mode
        if mode is FlightMode.MISSION and self.script is not None:
            return self.script.command(t_s, self.body)
        if mode is FlightMode.OFFBOARD and self._sp is not None:
            return self._follow(self._sp)
        if mode is FlightMode.HOLD and self._goto is not None and not self.failsafe:
            return self._follow(self._goto)
        return DriveCommand(0.0, 0.0)  # HOLD: stop

    def _follow(self, sp: OffboardSetpoint) -> DriveCommand:
        est = self.est
        cruise = self.body.shape.max_speed_m_s
        if sp.frame is SetpointFrame.BODY_NED and not math.isnan(sp.vel_m_s[0]):
            rate = 0.0 if math.isnan(sp.yaw_rate_rad_s) else sp.yaw_rate_rad_s
            return DriveCommand(sp.vel_m_s[0], rate)
        if not math.isnan(sp.pos_m[0]) and not math.isnan(sp.pos_m[1]):
            target = np.array(sp.pos_m[:2])
            if sp.frame is not SetpointFrame.LOCAL_NED:
                target = target + est.pos_ned_m[:2]
            dn, de = target - est.pos_ned_m[:2]
            dist = math.hypot(dn, de)
            if dist < ARRIVED_M:
                return DriveCommand(0.0, 0.0)
            return self._steer(math.atan2(de, dn), min(cruise, POSITION_GAIN * dist + 0.1))
        if not math.isnan(sp.vel_m_s[0]) and not math.isnan(sp.vel_m_s[1]):
            vn, ve = sp.vel_m_s[0], sp.vel_m_s[1]
            speed = math.hypot(vn, ve)
            if speed < 1e-3:
                return DriveCommand(0.0, 0.0)
            return self._steer(math.atan2(ve, vn), speed)
        return DriveCommand(0.0, 0.0)

    def _steer(self, heading_rad: float, speed_m_s: float) -> DriveCommand:
        err = wrap_pi(heading_rad - self.est.yaw_rad)
        # a differential drive turns on the spot when far off its heading
        return DriveCommand(speed_m_s * max(math.cos(err), 0.0), HEADING_GAIN * err)
