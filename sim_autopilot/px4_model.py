"""PX4's behaviour for a multicopter: commander, navigator and failsafes, with no MAVLink in it.

The model is driven by calls (``arm``, ``takeoff``, ``set_mode``, ``offboard_setpoint`` ...) that
return PX4's command results, and by ``control_step`` at the control rate. It writes PX4's
STATUSTEXTs to ``outbox``. Timings and texts follow what real PX4 SITL did (tests/data/px4_sih/
facts.md); the physics it flies is ``Multicopter``, the truth.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from . import failsafe
from .airframes import Airframe
from .estimator_error import AttitudeError, EstimatorError
from .land_detector import DetectorInputs, LandDetector
from .landing_target_estimator import IrlockReport, LandingTargetEstimator
from .modes import CommandResult, FlightMode, LandedState, Severity, StatusText
from .multicopter import AttitudeCommand, Multicopter
from .params import Params
from .position_control import PositionController, TrajectorySetpoint, VelocityLimits
from .precland import PrecisionLand, TargetPose
from .rotation import euler_to_matrix, matrix_to_euler, wrap_pi
from .setpoints import OffboardSetpoint, SetpointFrame

log = logging.getLogger(__name__)

OFFBOARD_SIGNAL_TIMEOUT_S = 0.5  # a setpoint stream older than this cannot start OFFBOARD (> 2 Hz)
# landed_state TAKING_OFF -> IN_AIR about 1 s after the climb (tests/data/px4_sih/facts.md 6)
IN_AIR_AFTER_TAKEOFF_S = 1.0
TAKEOFF_PRESS_VD_M_S = 2.6  # PX4's takeoff starts pressing down at this vd setpoint ...
# ... falling at this rate to 0, then the climb ramp begins. PX4 SITL's truth lifts off 2.8-3.6 s
# after its ramp starts (its recorded takeoffs; 3.3-3.6 s in fly's takeoffs on PX4 SITL,
# scripts/compare_px4_sitl.py): later than its setpoint alone makes this model's
# vehicle lift off, since PX4's thrust has first to undo what pressing wound into its velocity
# integrator. The slower fall folds that in.
TAKEOFF_PRESS_DECAY_M_S2 = 1.2
# After the ramp PX4 SITL climbs slower than MPC_TKO_SPEED: its EKF's height rises at 1.23-1.40 m/s
# over the middle of a takeoff (30-70 % of the climb, fly's takeoffs to 3-15 m on PX4 SITL,
# scripts/compare_px4_sitl.py) where MPC_TKO_SPEED is 1.5; its velocity loop falls short in a climb
# (tests/data/px4_sih/vel_step_up_1.csv: the EKF's 0.83-0.90 m/s for a 1 m/s setpoint). Fitted on
# those takeoffs' durations: this fraction of MPC_TKO_SPEED
TAKEOFF_CLIMB_FRACTION = 0.85
# The setpoint climbs no further than this ahead of the estimated height: PX4's takeoff ramp limits
# the climb's speed (src/modules/mc_pos_control/Takeoff/Takeoff.cpp, updateRamp); without this the
# model winds up a position the vehicle, still pressed down, has yet to reach, and overshoots to it
# (1.6 m/s). Fitted on fly's takeoffs on PX4 SITL (Hold +9.8 to +10.8 s after the takeoff for 7 m;
# this model +9.7 s): PX4 SITL alone, the takeoff 1.5 s after the arm, holds sooner, +8.9 s
# (scripts/px4_takeoff_timing.py), and lifts off 0.5 s sooner
TAKEOFF_SETPOINT_LEAD_M = 0.1
# the climb slows to the target altitude like sqrt(2 a d): PX4 SITL climbs at 0.7-0.85 m/s when
# it is NAV_MC_ALT_RAD (0.8 m) short of it
TAKEOFF_APPROACH_ACC_M_S2 = 0.4
TAKEOFF_DETECT_S = 0.75  # PX4 says "Takeoff detected" +0.6 to +0.9 s after NAV_TAKEOFF, while pressing
AUTO_APPROACH_ACC_M_S2 = 1.5  # braking in auto modes (PX4's jerk-limited planner, simplified)
DENIED_HEALTH = "Arming denied: Resolve system health failures first"
GROUND_CONTACT_SETPOINT = TrajectorySetpoint(acc_ned_m_s2=(0.0, 0.0, 100.0))


@dataclass(frozen=True, slots=True)
class EstimatedState:
    """What PX4's EKF reports (local NED, m, m/s, rad)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_body_rad_s: np.ndarray
    dist_bottom_m: float


class Px4Multicopter:
    """PX4 firmware on a multicopter, as seen from its MAVLink interface."""

    def __init__(
        self,
        frame: Airframe,
        params: Params,
        body: Multicopter,
        estimator_error: EstimatorError,
        ready_after_s: float = 3.7,
        healthy: bool = True,
        attitude_error: AttitudeError | None = None,
    ):
        self.frame = frame
        self.params = params
        self.body = body
        self.estimator_error = estimator_error
        self.attitude_error = attitude_error
        self.ready_after_s = ready_after_s
        self.healthy = healthy
        self.outbox: deque[StatusText] = deque(maxlen=64)
        self.armed = False
        self.mode = FlightMode.HOLD  # the user's intention
        self._failsafe_action = failsafe.Action.NONE  # the failsafe flying, while one is active
        self._sticky_action = failsafe.Action.NONE  # of those, the ones only a mode change or disarm clears
        self.detector = LandDetector()
        # PX4's local frame starts where it booted (the EKF origin, GPS_GLOBAL_ORIGIN); home is
        # where it armed last, in that frame (HOME_POSITION), and starts at the origin
        self.origin_ned_m = body.truth.pos_ned_m.copy()
        self.home_ned_m = np.zeros(3)
        self.controller = PositionController(params, frame.hover_thrust)
        self.attitude_cmd: AttitudeCommand | None = None
        self.position_target: TrajectorySetpoint | None = None  # what mc_pos_control flies
        self.trajectory_setpoint: TrajectorySetpoint | None = None  # what the mode asks of it
        self._t = 0.0
        self._armed_at_s = 0.0
        self._took_off_since_arm = False
        self._landed_at_s: float | None = None
        self._sp: OffboardSetpoint | None = None
        self._sp_resolved: TrajectorySetpoint | None = None
        self._sp_last_s = -math.inf
        self._gcs_heartbeat_s: float | None = None  # a ground station's latest HEARTBEAT (any link)
        self._manual_control_s: float | None = None  # the latest MANUAL_CONTROL (a MAVLink joystick)
        self._manual_lost_at_arming = True
        self._hold_target_ned_m: np.ndarray | None = None
        self.battery_critical_s: float | None = None  # when its battery went critical (a fault)
        self._battery_taken_over = False  # a mode change since took over from its failsafe
        # faults (world.py): what its estimate is off by on top. An EKF reset moves the local frame and
        # nothing held in it: in an auto mode PX4 re-projects the navigator's global setpoint every cycle
        # (FlightTaskAuto's reset handler only re-seeds its smoothing), so Hold flies the reset's delta
        self.report_offset_ne_m = (0.0, 0.0)
        self._hold_yaw_rad = 0.0
        self._auto_vel_sp = np.zeros(3)
        self._takeoff_started_s = 0.0
        self._takeoff_target_down_m = 0.0
        self._takeoff_sp_down_m = 0.0
        self._takeoff_reached_m = 0.0
        self._takeoff_in_air = False
        self._takeoff_done_s: float | None = None
        self._rtl_phase = "climb"
        # precision landing: the navigator's mode and the estimator module (started, as PX4's
        # irlock airframes start it: on PX4 SITL's SIH airframe it must be started by hand)
        self.precland = PrecisionLand(params)
        self._before_precland = FlightMode.HOLD
        self.target_estimator = LandingTargetEstimator(params)
        self.est = self._estimate()

    # -- state the MAVLink layer reports ------------------------------------------------------
    @property
    def failsafe(self) -> FlightMode | None:
        """The mode a failsafe flies instead of the user's, while one is active."""
        return failsafe.MODE.get(self._failsafe_action)

    @property
    def nav_mode(self) -> FlightMode:
        """The mode actually flying: the failsafe overrides the user's intention."""
        return self.failsafe or self.mode

    @property
    def landed(self) -> bool:
        return self.detector.landed

    @property
    def landed_state(self) -> LandedState:
        if self.detector.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF or (
            self._takeoff_done_s is not None and self._t - self._takeoff_done_s < IN_AIR_AFTER_TAKEOFF_S
        ):
            return LandedState.TAKING_OFF
        if (
            self.nav_mode is FlightMode.LAND
            or (self.mode is FlightMode.RTL and self._rtl_phase == "land")
            or (self.nav_mode is FlightMode.PRECLAND and self.precland.sp.land)
        ):
            return LandedState.LANDING
        return LandedState.IN_AIR

    def preflight_ok(self) -> bool:
        """PX4's pre_flight_checks_pass."""
        if self._t < self.ready_after_s or not self.healthy:
            return False
        return not (self.mode is FlightMode.OFFBOARD and not self.armed and not self._offboard_signal_ok())

    def _say(self, severity: Severity, text: str) -> None:
        log.debug("px4 statustext: %s", text)
        self.outbox.append(StatusText(severity, text))

    def reload_params(self) -> None:
        """A parameter changed (PARAM_SET): the attitude gains are cached in the body."""
        self.body.reload_params()

    # -- commands -----------------------------------------------------------------------------
    def arm(self) -> CommandResult:
        if self.armed:
            return CommandResult.ACCEPTED
        if self.mode is FlightMode.PRECLAND:  # HealthAndArmingChecks/checks/modeCheck.cpp
            self._say(Severity.CRITICAL, "Arming denied: Mode not suitable for arming")
            return CommandResult.TEMPORARILY_REJECTED
        if not self.preflight_ok():
            self._say(Severity.CRITICAL, DENIED_HEALTH)
            return CommandResult.TEMPORARILY_REJECTED
        self.armed = True
        self._manual_lost_at_arming = not self._manual_control_present()
        self.home_ned_m = self.est.pos_ned_m.copy()  # PX4 sets home on arming, where it is
        self._armed_at_s = self._t
        self._took_off_since_arm = False
        self.controller.reset()
        self._say(Severity.INFO, "Armed by external command")
        return CommandResult.ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult.ACCEPTED
        if not (self.detector.landed or self.detector.maybe_landed) and not force:  # Commander.cpp
            self._say(Severity.CRITICAL, "Disarming denied: not landed")
            return CommandResult.DENIED
        self._disarm("Disarmed by external command")
        return CommandResult.ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._failsafe_action = self._sticky_action = failsafe.Action.NONE
        self.attitude_cmd = None
        self._say(Severity.INFO, text)
        if self.mode is FlightMode.PRECLAND:  # it prevents arming: PX4 keeps the one before it
            self.mode = self._before_precland
        if self.mode is not FlightMode.OFFBOARD:  # PX4 shows the user's OFFBOARD intention again
            self.mode = FlightMode.HOLD

    def takeoff(self, altitude_amsl_m: float = math.nan, home_alt_amsl_m: float = 0.0) -> CommandResult:
        if not self.armed:
            self._say(Severity.CRITICAL, "Takeoff denied: disarmed")
            return CommandResult.TEMPORARILY_REJECTED
        if math.isnan(altitude_amsl_m):
            rel = self.params["MIS_TAKEOFF_ALT"]
            self._say(Severity.INFO, f"Using default takeoff altitude: {rel:.1f} m")
        else:
            rel = altitude_amsl_m - home_alt_amsl_m
        self._takeoff_target_down_m = float(self.home_ned_m[2] - rel)
        if self._takeoff_target_down_m > self.est.pos_ned_m[2]:  # not down: src/modules/navigator/takeoff.cpp
            self._takeoff_target_down_m = float(self.est.pos_ned_m[2])
            self._say(Severity.CRITICAL, "Already higher than takeoff altitude")
        height_m = float(self.home_ned_m[2]) - self._takeoff_target_down_m
        alt_rad_m = self.params["NAV_MC_ALT_RAD"]
        # reached once the estimated altitude is this short of it (half the climb if less: MissionBlock::
        # is_mission_item_reached_or_completed, src/modules/navigator/mission_block.cpp)
        self._takeoff_reached_m = height_m / 2 if 0 < height_m < alt_rad_m else alt_rad_m
        # in the air, mc_pos_control's takeoff is over (no press, no ramp: Takeoff.cpp's flight state)
        self._takeoff_in_air = not self.detector.landed
        self._takeoff_started_s = self._t
        self._takeoff_done_s = None
        self._enter(FlightMode.TAKEOFF)
        return CommandResult.ACCEPTED

    def land(self) -> CommandResult:
        self._say(Severity.INFO, "Landing at current position")
        self._enter(FlightMode.LAND)
        return CommandResult.ACCEPTED

    def precision_land(self) -> CommandResult:
        """AUTO.PRECLAND (DO_SET_MODE 4/9 or NAV_PRECLAND): the commander takes it in the air with a
        local position (src/modules/commander/ModeUtil/mode_requirements.cpp); on the ground too,
        though arming in it is refused."""
        if self.mode is FlightMode.PRECLAND:  # a command resent: no mode change, no new activation
            return CommandResult.ACCEPTED
        self._before_precland = self.mode  # PX4 keeps the mode for after a disarm (UserModeIntention.cpp)
        self._enter(FlightMode.PRECLAND)
        est = self.est
        self.precland.activate(self._t, est.pos_ned_m.tolist(), est.vel_ned_m_s.tolist())
        return CommandResult.ACCEPTED

    def landing_target_local(self, pos_ned_m: tuple[float, float, float]) -> None:
        """LANDING_TARGET in MAV_FRAME_LOCAL_NED with position_valid: landing_target_pose at once,
        stamped on receipt (PX4's timesync with a peer that does not answer it never converges)."""
        self.precland.target(TargetPose(self._t, tuple(float(v) for v in pos_ned_m)))

    def landing_target_angles(self, tan_x: float, tan_y: float) -> None:
        """LANDING_TARGET without position_valid: an irlock_report for the estimator, on receipt."""
        self.target_estimator.report(IrlockReport(self._t, tan_x, tan_y))

    def return_to_launch(self) -> CommandResult:
        if not self.armed or self.detector.landed:
            return CommandResult.TEMPORARILY_REJECTED
        self._rtl_phase = "climb"
        self._say(Severity.INFO, "RTL: start return")
        self._enter(FlightMode.RTL)
        return CommandResult.ACCEPTED

    def goto(self, target_ned_m: tuple[float, float, float], yaw_rad: float = math.nan) -> CommandResult:
        """DO_REPOSITION: hold at a new position (PX4 flies there in AUTO.LOITER)."""
        if not self.armed or self.detector.landed:
            return CommandResult.TEMPORARILY_REJECTED
        self._enter(FlightMode.HOLD)
        self._hold_target_ned_m = np.array(target_ned_m, dtype=float)
        if not math.isnan(yaw_rad):
            self._hold_yaw_rad = yaw_rad
        return CommandResult.ACCEPTED

    def set_mode(self, mode: FlightMode) -> CommandResult:
        if mode is FlightMode.OFFBOARD:
            return self._request_offboard()
        if mode is FlightMode.TAKEOFF:
            return self.takeoff()
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.RTL:
            return self.return_to_launch()
        if mode is FlightMode.HOLD:
            self._enter(FlightMode.HOLD)
            return CommandResult.ACCEPTED
        if mode is FlightMode.PRECLAND:
            return self.precision_land()
        # manual modes need RC, and there is none; no mission is loaded
        self._say(Severity.CRITICAL, f"Switching to {mode.value} is currently not available")
        return CommandResult.TEMPORARILY_REJECTED

    def _request_offboard(self) -> CommandResult:
        if not self.armed:  # PX4 accepts it on the ground, but then fails its preflight checks
            self._enter(FlightMode.OFFBOARD)
            return CommandResult.ACCEPTED
        if not self._offboard_signal_ok():
            self._say(Severity.CRITICAL, "Switching to Offboard is currently not available")
            return CommandResult.TEMPORARILY_REJECTED
        self._enter(FlightMode.OFFBOARD)
        return CommandResult.ACCEPTED

    def _enter(self, mode: FlightMode) -> None:
        if self._failsafe_action is not failsafe.Action.NONE and self.battery_critical_s is not None:
            self._battery_taken_over = True  # a mode change takes over from the battery failsafe, for good
        self._failsafe_action = self._sticky_action = failsafe.Action.NONE
        self.mode = mode
        self._hold_here()

    def _hold_here(self) -> None:
        """Auto modes start from where the vehicle is, as it moves."""
        est = self.est
        self._hold_target_ned_m = est.pos_ned_m.copy()
        self._hold_yaw_rad = est.yaw_rad
        self._auto_vel_sp = est.vel_ned_m_s.copy()

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """A SET_POSITION_TARGET_* arrived: resolve its frame now, as PX4's receiver does."""
        if not sp.has_any():
            return
        self._sp = sp
        self._sp_last_s = self._t
        self._sp_resolved = self._resolve(sp)

    @property
    def last_setpoint_s(self) -> float | None:
        """When the last offboard setpoint arrived (None: none yet)."""
        return None if math.isinf(self._sp_last_s) else round(self._sp_last_s, 4)

    def _offboard_signal_ok(self) -> bool:
        return self._t - self._sp_last_s <= OFFBOARD_SIGNAL_TIMEOUT_S

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived (MAVSDK's too: it speaks as a ground station)."""
        self._gcs_heartbeat_s = self._t

    def manual_control(self) -> None:
        """A MANUAL_CONTROL arrived: a MAVLink joystick, if COM_RC_IN_MODE takes one (1, 2, 3)."""
        if int(self.params["COM_RC_IN_MODE"]) in (1, 2, 3):
            self._manual_control_s = self._t
            self._manual_lost_at_arming = False  # back: watched from now on (failsafe.cpp)

    def _manual_control_present(self) -> bool:
        last = self._manual_control_s
        return last is not None and self._t - last <= self.params["COM_RC_LOSS_T"]

    def _resolve(self, sp: OffboardSetpoint) -> TrajectorySetpoint:
        est = self.est
        pos, vel, acc = np.array(sp.pos_m), np.array(sp.vel_m_s), np.array(sp.acc_m_s2)
        yaw = sp.yaw_rad
        if sp.frame is SetpointFrame.BODY_NED:
            c, s = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            pos, vel, acc = rot @ pos, rot @ vel, rot @ acc
            if not math.isnan(yaw):
                yaw = wrap_pi(yaw + est.yaw_rad)
        if sp.frame is not SetpointFrame.LOCAL_NED:
            pos = pos + est.pos_ned_m
        return TrajectorySetpoint(tuple(pos), tuple(vel), tuple(acc), yaw, sp.yaw_rate_rad_s)

    # -- the control tick ---------------------------------------------------------------------
    def _estimate(self) -> EstimatedState:
        tr = self.body.truth
        roll, pitch, yaw = matrix_to_euler(tr.rot)
        if self.attitude_error is not None and self.attitude_error.enabled:  # the EKF's, not the truth
            er, ep, ey = self.attitude_error.error_rad
            roll, pitch, yaw = roll + er, pitch + ep, wrap_pi(yaw + ey)
        pos = tr.pos_ned_m - self.origin_ned_m + self.estimator_error.pos_ned_m
        if self.report_offset_ne_m != (0.0, 0.0):  # faults: a GPS jump, a reset of its frame
            pos = pos + np.array([*self.report_offset_ne_m, 0.0])
        return EstimatedState(
            pos_ned_m=pos,
            vel_ned_m_s=tr.vel_ned_m_s + self.estimator_error.vel_ned_m_s,
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            rate_body_rad_s=tr.rate_body_rad_s.copy(),
            dist_bottom_m=max(tr.surface.down_m - tr.pos_ned_m[2], 0.0),
        )

    def control_step(self, t_s: float, dt: float) -> None:
        """Commander, navigator and position control, once per control period."""
        self._t = t_s
        self.estimator_error.step(dt, grounded=self.body.truth.grounded)
        if self.attitude_error is not None:
            self.attitude_error.step(dt)
        self.est = self._estimate()
        self._run_target_estimator()
        self._update_land_detector()
        self._check_failsafes()
        if not self.armed:
            self.attitude_cmd = None
            self.position_target = self.trajectory_setpoint = None
            return
        sp, limits, tilt_max = self._navigate(dt)
        self.trajectory_setpoint = sp
        pressing = self.mode is FlightMode.TAKEOFF and sp is not None
        if sp is None or (self.detector.landed and not (pressing or self._wants_takeoff(sp))):
            self.position_target = sp
            self.attitude_cmd = AttitudeCommand(
                tuple(self.body.truth.rot.ravel().tolist()), 0.0
            )  # idle on the ground
            self.controller.reset()
            return
        if self.detector.ground_contact and self._took_off_since_arm:
            # mc_pos_control's flying_but_ground_contact (src/modules/mc_pos_control/
            # MulticopterPositionControl.cpp): no position or velocity, a high downwards acceleration
            # so there is no thrust but MPC_THR_MIN, level, and no integrator wind-up
            sp = GROUND_CONTACT_SETPOINT
            self.controller.reset()
        self.position_target = sp
        est = self.est
        self.attitude_cmd = self._in_true_attitude(
            self.controller.update(sp, est.pos_ned_m, est.vel_ned_m_s, est.yaw_rad, dt, limits, tilt_max)
        )

    def _run_target_estimator(self) -> None:
        if self.target_estimator.idle:  # every control tick of every flight: nothing to build for it
            return
        est = self.est
        ranged = self.body.frame.range_sensor
        r_ned_body = euler_to_matrix(est.roll_rad, est.pitch_rad, est.yaw_rad)
        pose = self.target_estimator.step(
            self._t, r_ned_body, est.pos_ned_m, est.vel_ned_m_s, est.dist_bottom_m if ranged else None
        )
        if pose is not None:
            self.precland.target(pose)

    def _in_true_attitude(self, cmd: AttitudeCommand) -> AttitudeCommand:
        """PX4 steers its estimated attitude to the setpoint; the rigid body's controller steers the
        true one: the setpoint less the estimate's error is where the truth ends up."""
        if self.attitude_error is None or not self.attitude_error.enabled:
            return cmd
        roll, pitch, yaw = matrix_to_euler(np.array(cmd.attitude_flat).reshape(3, 3))
        er, ep, ey = self.attitude_error.error_rad
        flat = tuple(euler_to_matrix(roll - er, pitch - ep, yaw - ey).ravel().tolist())
        return replace(cmd, attitude_flat=flat)

    def _wants_takeoff(self, sp: TrajectorySetpoint | None) -> bool:
        """PX4's takeoff state machine: the setpoint asks to climb (and the motors have spun up)."""
        if sp is None or self._t - self._armed_at_s < self.params["COM_SPOOLUP_TIME"]:
            return False
        if self.mode is FlightMode.TAKEOFF:
            return self._t - self._takeoff_started_s >= TAKEOFF_DETECT_S
        vz, z = sp.vel_ned_m_s[2], sp.pos_ned_m[2]
        return (not math.isnan(vz) and vz < -0.05) or (not math.isnan(z) and z < self.est.pos_ned_m[2] - 0.3)

    def _update_land_detector(self) -> None:
        sp, est, cmd = self.trajectory_setpoint, self.est, self.attitude_cmd
        inputs = DetectorInputs(
            armed=self.armed,
            thrust=cmd.thrust_norm if cmd is not None else 0.0,
            hover_thrust=self.controller.hover_thrust,
            min_thrust=self.params["MPC_THR_MIN"],
            vel_ned_m_s=tuple(est.vel_ned_m_s.tolist()),
            rate_xy_rad_s=math.hypot(est.rate_body_rad_s[0], est.rate_body_rad_s[1]),
            setpoint_vz_m_s=sp.vel_ned_m_s[2] if sp is not None else math.nan,
            truly_grounded=self.body.truth.grounded,
            wants_takeoff=self._wants_takeoff(sp),
        )
        change = self.detector.update(self._t, inputs, self.params)
        if change == "takeoff":
            self._took_off_since_arm = True
            self._landed_at_s = None
            self._say(Severity.INFO, "Takeoff detected")
        elif change == "landed" and self.armed:
            self._landed_at_s = self._t
            self._say(Severity.INFO, "Landing detected")

    def _check_failsafes(self) -> None:
        p = self.params
        if not self.armed:
            return
        if self.detector.landed:
            if self._took_off_since_arm and self._landed_at_s is not None:
                if self._t - self._landed_at_s >= p["COM_DISARM_LAND"]:
                    self._disarm("Disarmed by landing")
            elif (
                not self._took_off_since_arm
                and self.mode is not FlightMode.TAKEOFF
                and self._t - self._armed_at_s >= p["COM_DISARM_PRFLT"]
            ):
                self._disarm("Disarmed by auto preflight disarming")
            return
        # the most severe active one flies. A link-loss or battery action sticks till a mode change or
        # the disarm (ClearCondition::OnModeChangeOrDisarm); the offboard loss is a mode fallback
        # (Failsafe::checkModeFallback) that clears with its condition: setpoints back, OFFBOARD again
        # (measured on PX4 SITL: scripts/px4_offboard_resume.py)
        self._sticky_action = max(self._sticky_action, *self._failsafe_conditions(), failsafe.Action.NONE)
        action = max(self._sticky_action, self._offboard_loss_action())
        if action > self._failsafe_action:
            self._engage(action)
        elif action < self._failsafe_action:  # only the offboard loss clears by itself
            self._failsafe_action = action

    def _offboard_loss_action(self) -> failsafe.Action:
        p = self.params
        if self.mode is FlightMode.OFFBOARD and self._t - self._sp_last_s > p["COM_OF_LOSS_T"]:
            return failsafe.OFFBOARD_LOSS.get(int(p["COM_OBL_RC_ACT"]), failsafe.Action.FALLBACK_POSCTL)
        return failsafe.Action.NONE

    def _failsafe_conditions(self) -> list[failsafe.Action]:
        """The actions of PX4's failsafe conditions that hold now, but the offboard loss's
        (failsafe.cpp, checkStateAndMode)."""
        p, t, out = self.params, self._t, []
        dll = failsafe.LINK_LOSS.get(int(p["NAV_DLL_ACT"]), failsafe.Action.NONE)
        if (
            dll
            and self._gcs_heartbeat_s is not None
            and t - self._gcs_heartbeat_s > p["COM_DL_LOSS_T"]
            and self.mode not in (FlightMode.LAND, FlightMode.PRECLAND)  # failsafe.cpp: landing already
        ):
            out.append(dll)
        battery = self._battery_action()
        if battery is not None:
            out.append(battery)
        rcl = failsafe.LINK_LOSS.get(int(p["NAV_RCL_ACT"]), failsafe.Action.NONE)
        if (
            rcl
            and int(p["COM_RC_IN_MODE"]) != 4  # 4: manual control disabled
            and not self._manual_lost_at_arming
            and not self._manual_control_present()
            and not failsafe.ignored(self.mode, int(p["COM_RCL_EXCEPT"]))
        ):
            out.append(rcl)
        return out

    def battery_critical(self) -> None:
        """The battery at its critical level from now on (a battery_critical fault)."""
        if self.battery_critical_s is None:
            self.battery_critical_s = self._t
            self._say(Severity.EMERGENCY, "Critical battery")

    def _battery_action(self) -> failsafe.Action | None:
        """At a critical battery, COM_LOW_BAT_ACT's action, deferred: Hold for COM_FAIL_ACT_T first
        (failsafe.py's BATTERY_CRITICAL). None: only a warning, or a mode change since took over from
        it (PX4 lets a mode switch take over), or it would Return while PX4 lands or returns already."""
        p, since = self.params, self.battery_critical_s
        action = failsafe.BATTERY_CRITICAL.get(int(p["COM_LOW_BAT_ACT"])) if since is not None else None
        if action is None or self._battery_taken_over:
            return None
        if action is failsafe.Action.RTL and self.mode in (FlightMode.LAND, FlightMode.RTL):
            return None  # landing or returning already: PX4 only warns (a Return never replaces a Land)
        if action in (failsafe.Action.RTL, failsafe.Action.LAND) and self.mode is FlightMode.PRECLAND:
            return None  # a precision landing goes on (src/modules/commander/failsafe/framework.cpp)
        delay_s = p["COM_FAIL_ACT_T"]
        return failsafe.Action.HOLD if delay_s > 0.1 and self._t - since < delay_s else action

    def _engage(self, action: failsafe.Action) -> None:
        self._failsafe_action = action
        delaying = action is failsafe.Action.HOLD and self._battery_action() is failsafe.Action.HOLD
        hold_s = self.params["COM_FAIL_ACT_T"]
        self._say(
            Severity.CRITICAL,
            f"Failsafe activated: entering Hold for {hold_s:g} seconds" if delaying else "Failsafe activated",
        )
        if action in (failsafe.Action.DISARM, failsafe.Action.TERMINATE):  # the motors stop, in the air
            self._disarm("Failsafe: motors stopped" if action is failsafe.Action.TERMINATE else "Disarmed")
            return
        self._hold_here()
        self._rtl_phase = "climb"

    def _limits(self, xy_m_s: float) -> VelocityLimits:
        p = self.params
        return VelocityLimits(xy_m_s, p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])

    def _navigate(self, dt: float) -> tuple[TrajectorySetpoint | None, VelocityLimits, float | None]:
        """Choose the trajectory setpoint for the active mode (None: idle on the ground)."""
        p = self.params
        mode = self.nav_mode
        spooling = self._t - self._armed_at_s < p["COM_SPOOLUP_TIME"]
        cruise = self._limits(p["MPC_XY_CRUISE"])
        if mode is FlightMode.OFFBOARD:
            if self._sp_resolved is None or (self.detector.landed and spooling):
                return None, cruise, None
            return self._sp_resolved, self._limits(p["MPC_XY_VEL_MAX"]), None
        if mode in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.STABILIZED):  # a fallback, no RC
            return self._hold_xy_descend(dt, p["MPC_LAND_SPEED"]), cruise, None
        if mode is FlightMode.TAKEOFF:
            return self._takeoff_setpoint(dt, spooling), cruise, math.radians(p["MPC_TILTMAX_LND"])
        if mode is FlightMode.LAND:
            return self._hold_xy_descend(dt, self._land_speed()), cruise, math.radians(p["MPC_TILTMAX_LND"])
        if mode is FlightMode.RTL:
            return self._rtl_setpoint(dt), cruise, None
        if mode is FlightMode.PRECLAND:
            return self._precland_setpoint(dt), cruise, math.radians(p["MPC_TILTMAX_LND"])
        if self.detector.landed:  # HOLD on the ground: idle
            return None, cruise, None
        return self._goto_setpoint(self._hold_target_ned_m, dt), cruise, None

    def _goto_setpoint(self, target: np.ndarray, dt: float, vertical: bool = True) -> TrajectorySetpoint:
        """Fly to ``target`` at cruise speed, braking on approach, with PX4's acceleration limit."""
        p = self.params
        est = self.est
        err = target - est.pos_ned_m
        dist_xy = math.hypot(err[0], err[1])
        v_des = np.zeros(3)
        if dist_xy > 1e-6:
            speed = min(
                p["MPC_XY_CRUISE"], p["MPC_XY_P"] * dist_xy, math.sqrt(2 * AUTO_APPROACH_ACC_M_S2 * dist_xy)
            )
            v_des[:2] = err[:2] / dist_xy * speed
        if vertical:
            v_des[2] = min(max(p["MPC_Z_P"] * err[2], -p["MPC_Z_VEL_MAX_UP"]), p["MPC_Z_V_AUTO_DN"])
        dv = v_des - self._auto_vel_sp
        max_dv_xy = p["MPC_ACC_HOR"] * dt
        n = math.hypot(dv[0], dv[1])
        if n > max_dv_xy:
            dv[:2] *= max_dv_xy / n
        dv[2] = min(max(dv[2], -p["MPC_ACC_UP_MAX"] * dt), p["MPC_ACC_DOWN_MAX"] * dt)
        self._auto_vel_sp = self._auto_vel_sp + dv
        return TrajectorySetpoint(vel_ned_m_s=tuple(self._auto_vel_sp), yaw_rad=self._hold_yaw_rad)

    def _hold_xy_descend(self, dt: float, speed_m_s: float) -> TrajectorySetpoint:
        horiz = self._goto_setpoint(self._hold_target_ned_m, dt, vertical=False)
        vel = (horiz.vel_ned_m_s[0], horiz.vel_ned_m_s[1], speed_m_s)
        return TrajectorySetpoint(vel_ned_m_s=vel, yaw_rad=self._hold_yaw_rad)

    def _land_speed(self) -> float:
        """PX4's AUTO.LAND descent speed (FlightTaskAuto::_prepareLandSetpoints in
        src/modules/flight_mode_manager/tasks/Auto/FlightTaskAuto.cpp): MPC_Z_VEL_MAX_DN above
        MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2, linear between; with a distance sensor,
        MPC_LAND_CRWL from MPC_LAND_ALT3 down. The height is the distance sensor's, else the height
        above home (FlightTask::_evaluateDistanceToGround)."""
        p, est = self.params, self.est
        ranged = self.body.frame.range_sensor
        h = est.dist_bottom_m if ranged else self.home_ned_m[2] - est.pos_ned_m[2]
        if ranged and h <= p["MPC_LAND_ALT3"]:
            return p["MPC_LAND_CRWL"]
        lo, hi = p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"]
        frac = min(max((h - lo) / (hi - lo), 0.0), 1.0) if hi > lo else float(h > lo)
        return p["MPC_LAND_SPEED"] + frac * (p["MPC_Z_VEL_MAX_DN"] - p["MPC_LAND_SPEED"])

    def _takeoff_setpoint(self, dt: float, spooling: bool) -> TrajectorySetpoint | None:
        """PX4's takeoff profile, read off the POSITION_TARGET_LOCAL_NED of a recorded PX4 SITL
        takeoff (tests/data/px4_sih/facts.md): press on the ground (vd falling from +2.6 m/s), then
        a climb ramp to TAKEOFF_CLIMB_FRACTION x MPC_TKO_SPEED over MPC_TKO_RAMP_T, then a
        square-root approach; done (Hold) once the estimated altitude is within _takeoff_reached_m.
        The ramp starts once the motors have spun up (COM_SPOOLUP_TIME after arming) and the
        takeoff is asked for, whichever is later (src/modules/mc_pos_control/Takeoff/Takeoff.cpp:
        spoolup -> ready_for_takeoff -> rampup)."""
        p = self.params
        if spooling:
            return None
        horiz = self._goto_setpoint(self._hold_target_ned_m, dt, vertical=False)
        est_down_m = float(self.est.pos_ned_m[2])
        since = self._t - max(self._takeoff_started_s, self._armed_at_s + p["COM_SPOOLUP_TIME"])
        if self._takeoff_in_air:
            since = math.inf
        press_vd = TAKEOFF_PRESS_VD_M_S - TAKEOFF_PRESS_DECAY_M_S2 * since
        if press_vd > 0:
            self._takeoff_sp_down_m = est_down_m
            vd, pos_d = press_vd, math.nan
        else:
            ramp_t = since - TAKEOFF_PRESS_VD_M_S / TAKEOFF_PRESS_DECAY_M_S2
            remaining = max(self._takeoff_sp_down_m - self._takeoff_target_down_m, 0.0)
            climb = min(
                TAKEOFF_CLIMB_FRACTION * p["MPC_TKO_SPEED"] * min(ramp_t / p["MPC_TKO_RAMP_T"], 1.0),
                math.sqrt(2 * TAKEOFF_APPROACH_ACC_M_S2 * remaining),
            )
            vd = -climb
            self._takeoff_sp_down_m = max(
                self._takeoff_sp_down_m + vd * dt,
                self._takeoff_target_down_m,
                est_down_m - TAKEOFF_SETPOINT_LEAD_M,
            )
            pos_d = self._takeoff_sp_down_m
        if est_down_m - self._takeoff_target_down_m < self._takeoff_reached_m:  # done: Hold flies the rest
            self._takeoff_done_s = self._t
            self.mode = FlightMode.HOLD
            self._hold_target_ned_m = np.array(
                [self._hold_target_ned_m[0], self._hold_target_ned_m[1], self._takeoff_target_down_m]
            )
            self._auto_vel_sp = np.array([horiz.vel_ned_m_s[0], horiz.vel_ned_m_s[1], min(vd, 0.0)])
        return TrajectorySetpoint(
            pos_ned_m=(math.nan, math.nan, pos_d),
            vel_ned_m_s=(horiz.vel_ned_m_s[0], horiz.vel_ned_m_s[1], vd),
            yaw_rad=self._hold_yaw_rad,
        )

    def _precland_setpoint(self, dt: float) -> TrajectorySetpoint:
        """The navigator's precision landing (precland.py): a POSITION setpoint flown as Hold flies
        one, or LAND: PX4's land descent over the target's horizontal position."""
        est = self.est
        pos, vel = est.pos_ned_m.tolist(), est.vel_ned_m_s.tolist()
        sp = self.precland.step(self._t, pos, vel, self.detector.landed)
        if sp.land:
            self._hold_target_ned_m = np.array([*sp.ne_m, est.pos_ned_m[2]])
            return self._hold_xy_descend(dt, self._land_speed())
        return self._goto_setpoint(np.array([*sp.ne_m, sp.down_m]), dt)

    def _rtl_setpoint(self, dt: float) -> TrajectorySetpoint:
        p = self.params
        est = self.est
        return_down = min(self.home_ned_m[2] - p["RTL_RETURN_ALT"], est.pos_ned_m[2])
        if self._rtl_phase == "climb":
            target = np.array([est.pos_ned_m[0], est.pos_ned_m[1], return_down])
            if abs(est.pos_ned_m[2] - return_down) < p["NAV_MC_ALT_RAD"]:
                self._rtl_phase = "return"
                self._hold_target_ned_m = np.array([self.home_ned_m[0], self.home_ned_m[1], est.pos_ned_m[2]])
            return self._goto_setpoint(target, dt)
        if self._rtl_phase == "return":
            err = self._hold_target_ned_m[:2] - est.pos_ned_m[:2]
            if math.hypot(err[0], err[1]) < p["NAV_ACC_RAD"] / 2:
                self._rtl_phase = "land"
            return self._goto_setpoint(self._hold_target_ned_m, dt)
        return self._hold_xy_descend(dt, self._land_speed())
