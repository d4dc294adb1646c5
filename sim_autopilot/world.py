"""The world: both vehicles, the wind and the contact between them, advanced in integer ticks.

``t = tick * dt``; physics runs at ``physics_hz`` and the PX4 models at the 100 Hz control rate
(every ``physics_hz / 100`` ticks). Positions here are the truth, in the world's NED frame (origin
at the home point, on the ground); each vehicle's PX4 reports in its own local frame.
"""

from __future__ import annotations

import math

import numpy as np

from .airframes import airframe
from .camera.camera import DownwardCamera
from .contact import ContactParams
from .errors import SimError
from .estimator_error import AttitudeError, EstimatorError
from .external_uav import ExternalUav
from .faults import Faults
from .geo import GeoPoint
from .modes import FlightMode
from .multicopter import Multicopter, Surface
from .params import Params
from .px4_model import Px4Multicopter
from .rover_model import Px4Rover
from .truth_recorder import TruthRecorder
from .ugv import ScriptRunner, UgvBody, UgvShape
from .wind import Wind
from .world_file import EstimatorErrorSpec, WorldConfig

CONTROL_HZ = 100
GROUND = Surface(0.0)  # the flat ground, under the vehicle wherever the deck is not
# a UAV on the deck (its centre of mass at the deck's height at rest) is on it while no lower than
# this under its top: pressed into its feet's springs (an impact at 2 m/s presses them about 5 cm),
# or tipped over onto its motors (0.15 m for the X500); lower, it is beside the UGV
BESIDE_DECK_M = 0.25


# a pilot's or ground station's mode (fault_spec.PilotTakeover) as the simulator's PX4 names it
TAKEOVER_MODES = {
    "AUTO.LOITER": FlightMode.HOLD,
    "AUTO.LAND": FlightMode.LAND,
    "AUTO.RTL": FlightMode.RTL,
}


DESCENDING_M_S = 0.05  # a height trigger fires coming down faster than this


class World:
    """``external_uav``: the UAV is a real PX4 (external_uav.py) that flies itself; the world
    follows its ground truth instead of simulating it, and serves only the UGV and the camera."""

    def __init__(self, config: WorldConfig, external_uav: ExternalUav | None = None):
        if config.physics_hz % CONTROL_HZ:
            raise SimError(f"physics_hz {config.physics_hz} is not a multiple of {CONTROL_HZ} Hz")
        self.config = config
        self.tick = 0
        self.physics_hz = config.physics_hz
        self.dt = 1.0 / config.physics_hz
        self.control_divider = config.physics_hz // CONTROL_HZ
        self.control_dt = 1.0 / CONTROL_HZ
        self.home = GeoPoint(config.home.lat_deg, config.home.lon_deg, config.home.alt_amsl_m)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(8)]

        u = config.ugv
        shape = UgvShape(
            length_m=u.shape.length_m,
            width_m=u.shape.width_m,
            height_m=u.shape.height_m,
            max_speed_m_s=u.shape.max_speed_m_s,
            max_accel_m_s2=u.shape.max_accel_m_s2,
            max_yaw_rate_rad_s=math.radians(u.shape.max_yaw_rate_deg_s),
        )
        self.ugv_body = UgvBody(shape, u.start.north_m, u.start.east_m, math.radians(u.start.heading_deg))
        script = ScriptRunner(u.motion.segments, u.motion.loop) if u.motion else None
        gps = EstimatorErrorSpec(
            enabled=u.gps.sigma_m > 0 or u.gps.vel_sigma_m_s > 0 or u.gps.alt_sigma_m > 0,
            pos_horizontal_sigma_m=u.gps.sigma_m,
            pos_vertical_sigma_m=u.gps.alt_sigma_m,
            vel_horizontal_sigma_m_s=u.gps.vel_sigma_m_s,
            vel_vertical_sigma_m_s=0.0,
            correlation_time_s=u.gps.correlation_time_s,
        )
        ugv_params = Params(overrides={"MAV_SYS_ID": 2, "MAV_TYPE": 10, **u.params})
        vel_noise = (u.gps.vel_noise_sigma_m_s, rngs[7])
        self.ugv = Px4Rover(
            self.ugv_body, ugv_params, EstimatorError(gps, rngs[0]), script, vel_noise=vel_noise
        )

        self.external_uav = external_uav
        if external_uav is not None:
            self.uav = self.uav_body = external_uav
        else:
            self._build_uav(config, shape, rngs[1], rngs[5])
        w = config.wind
        self.wind = Wind((w.mean_north_m_s, w.mean_east_m_s, 0.0), w.gust_sigma_m_s, w.gust_time_s, rngs[2])
        self.faults = Faults(config.faults, rngs[4])
        self._wind_ned_m_s = self.wind.ned_m_s
        self.recorder = TruthRecorder(self)
        self._motion_start = u.motion.start if u.motion else None
        self._camera_rng = rngs[3]
        self._camera_imperfection_rng = rngs[6]  # its mounting, its calibration, its latency
        self._camera: DownwardCamera | None = None

    def _build_uav(
        self, config: WorldConfig, shape: UgvShape, rng: np.random.Generator, att_rng: np.random.Generator
    ) -> None:
        a = config.uav
        frame = airframe(a.airframe)
        if a.start.on_ugv:
            n, e = self.ugv_body.deck_point_ned(a.start.north_m, a.start.east_m)
            start = (n, e, -shape.height_m)
        else:
            start = (a.start.north_m, a.start.east_m, 0.0)
        uav_params = Params(overrides=a.params)
        contact = ContactParams(a.contact.friction, a.contact.damping_ratio, a.contact.deflection_m)
        self.uav_body = Multicopter(frame, uav_params, start, math.radians(a.start.yaw_deg), contact)
        self.uav_body.truth.surface = self._surface_at(start[0], start[1], down_m=start[2] - 1e-6)
        est = EstimatorError(a.estimator_error, rng)
        attitude = AttitudeError(a.attitude_error, att_rng)
        self.uav = Px4Multicopter(frame, uav_params, self.uav_body, est, a.ready_after_s, a.healthy, attitude)

    @property
    def camera(self) -> DownwardCamera:
        """The UAV's downward camera, built on first use (rendering costs nothing until asked for)."""
        if self._camera is None:
            self._camera = DownwardCamera(self, self._camera_rng, self._camera_imperfection_rng)
        return self._camera

    @property
    def camera_if_built(self) -> DownwardCamera | None:
        """The camera if anything has used it (the report's false-marker counts), else None."""
        return self._camera

    @property
    def time_s(self) -> float:
        return self.tick * self.dt

    @property
    def uav_boot_time_s(self) -> float:
        """Now on the UAV's boot clock (ATTITUDE.time_boot_ms's time base): the simulation time, or
        an external PX4's own, at the truth in use."""
        return self.time_s if self.external_uav is None else self.external_uav.truth_time_s

    def _surface_at(
        self,
        north_m: float,
        east_m: float,
        pivot_ned_m: tuple[float, float] | None = None,
        down_m: float = -math.inf,
    ) -> Surface:
        """What is under a UAV at (``north_m``, ``east_m``), its centre of mass at ``down_m`` (at
        rest, at the surface's height): the deck from above only (a UAV lower than its top is beside
        the UGV, over the ground, unless it is down on the deck: pressed into its springs, or tipped
        over on it, at most BESIDE_DECK_M, having been on it). ``pivot_ned_m``: where the UGV's
        centre was before this tick's step (a rider turns about it)."""
        b = self.ugv_body
        pressed = BESIDE_DECK_M if self.uav_body.truth.surface.name == "ugv_deck" else 0.0
        if b.contains(north_m, east_m) and down_m <= -b.shape.height_m + pressed:
            pivot_ned_m = pivot_ned_m or (b.north_m, b.east_m)
            return Surface(
                down_m=-b.shape.height_m,
                vel_ned_m_s=b.vel_ned_m_s,
                yaw_rate_rad_s=b.yaw_rate_rad_s,
                pivot_ned_m=pivot_ned_m,
                name="ugv_deck",
            )
        return GROUND

    def step(self) -> None:
        """Advance one physics tick."""
        t = self.time_s
        if self.tick % self.control_divider == 0:
            self._maybe_start_script(t)
            if self.faults.faults:
                self._apply_faults(t)
            self.uav.control_step(t, self.control_dt)
            self.ugv.control_step(t, self.control_dt)
            self.wind.step(self.control_dt)
            self._wind_ned_m_s = self._with_gusts(t)
            self.recorder.sample(t)
        drive = self.ugv.drive
        pivot = (self.ugv_body.north_m, self.ugv_body.east_m)
        self.ugv_body.step(self.dt, drive.speed_m_s, drive.yaw_rate_rad_s, drive.accel_m_s2, drive.brake_m_s2)
        pos = self.uav_body.truth.pos_ned_m
        was_grounded = self.uav_body.truth.grounded
        under = self._surface_at(pos[0], pos[1], pivot, pos[2])
        contact = self.uav_body.step(self.dt, self.uav.attitude_cmd, self._wind_ned_m_s, under)
        if contact is not None:
            self.recorder.touchdown(t + self.dt, contact)
        elif was_grounded and not self.uav_body.truth.grounded:
            self.recorder.liftoff(t + self.dt)
        self.tick += 1

    def _apply_faults(self, t: float) -> None:
        """Fire the faults that are due, and set what the active ones change (fault_spec.py)."""
        f = self.faults
        mn, me, md = self.marker_ned_m()
        tr = self.uav_body.truth
        p = tr.pos_ned_m
        descending = tr.vel_ned_m_s[2] > DESCENDING_M_S
        f.update(
            t,
            self.recorder.first_liftoff_s,
            md - p[2],
            math.hypot(p[0] - mn, p[1] - me),
            descending,
            tr.grounded,
        )
        own_uav = self.external_uav is None  # a real PX4 takes no faults of its own from here
        for fired in f.new:
            fault = fired.fault
            if fault.type == "pilot_takeover" and own_uav:
                self.uav.set_mode(TAKEOVER_MODES[fault.mode])
            elif fault.type == "battery_critical" and own_uav:
                self.uav.battery_critical()
            elif fault.type == "ugv_brake":
                self.ugv.brake(fault.decel_m_s2)
        self.ugv.turn_rad_s = f.ugv_turn_rad_s(t)
        self.ugv.report_offset_ne_m = f.offset_ne_m("ugv", t)
        if own_uav:
            self.uav.report_offset_ne_m = f.offset_ne_m("uav", t)

    def _with_gusts(self, t: float) -> tuple[float, float, float]:
        if not self.faults.faults:
            return self.wind.ned_m_s
        gn, ge = self.faults.gust_ne_m_s(t)
        wn, we, wd = self.wind.ned_m_s
        return (wn + gn, we + ge, wd)

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds * self.physics_hz)):
            self.step()

    def _maybe_start_script(self, t: float) -> None:
        s = self._motion_start
        if s is None or self.ugv.script_started:
            return
        if s.at_s is not None and t >= s.at_s:
            self.ugv.start_script()
        elif s.after_uav_liftoff_s is not None:
            liftoff = self.recorder.first_liftoff_s
            if liftoff is not None and t >= liftoff + s.after_uav_liftoff_s:
                self.ugv.start_script()

    def marker_ned_m(self) -> tuple[float, float, float]:
        """Truth: the centre of the deck's marker, world NED."""
        m = self.config.ugv.marker
        n, e = self.ugv_body.deck_point_ned(m.offset_forward_m, m.offset_right_m)
        return n, e, -self.ugv_body.shape.height_m
