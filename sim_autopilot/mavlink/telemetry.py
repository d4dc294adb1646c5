"""The messages PX4 streams, encoded from a behaviour model's *reported* state.

Field values that are constants here (sensor bitmasks, AUTOPILOT_VERSION, GPS accuracies,
battery) were read off real PX4 SITL's traffic (tests/data/px4_sih/facts.md).
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development  # CURRENT_MODE is not in pymavlink's common yet

from ..geo import GeoPoint, ned_to_geo
from ..modes import FlightMode
from ..rotation import euler_to_matrix, matrix_to_quaternion
from . import px4_modes

MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GROUND_ROVER = 10
MAV_AUTOPILOT_PX4 = 12

# SYS_STATUS as PX4 SITL sends it; PREARM_CHECK (bit 28) is set while the vehicle is armable
SENSORS_PRESENT = 33570861
SENSORS_ENABLED = 33636397
SENSORS_HEALTH = 857786431
PREARM_CHECK = 0x10000000
CAPABILITIES = 59647  # 0xE8FF, PX4's AUTOPILOT_VERSION.capabilities
PARAM_ENCODE_BYTEWISE = 16

MAV_STATE_UNINIT, MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 0, 3, 4, 5
# PX4 publishes vehicle_status at 2 Hz, and at once when it changes (src/modules/commander/Commander.cpp)
STATUS_PERIOD_S = 0.5


class TelemetryEncoder:
    """Encodes one emulated system's messages (own MAVLink encoder, so its own sequence numbers)."""

    def __init__(
        self, model, sysid: int, vehicle_type: int, world_ref: GeoPoint, origin_ned_m, boot_unix_s: float
    ):
        self.model = model
        self.sysid = sysid
        self.vehicle_type = vehicle_type
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        # the vehicle's local frame starts at its boot point (PX4's EKF origin); its home is where
        # it armed last, in that frame (model.home_ned_m)
        self.origin = ned_to_geo(world_ref, *origin_ned_m)
        self._boot_unix_s = boot_unix_s
        self._statustext_id = 0
        self._mode_sent: tuple[tuple[int, int], float] | None = None  # CURRENT_MODE's last: modes, when

    def pack(self, msg) -> bytes:
        return msg.pack(self.mav)

    # -- state derived as PX4 derives it --------------------------------------------------------
    def flight_mode(self) -> FlightMode:
        return self.model.nav_mode  # the failsafe's mode while it is active, else the user's

    def system_status(self) -> int:
        m = self.model
        if m.armed:
            return MAV_STATE_CRITICAL if m.failsafe else MAV_STATE_ACTIVE
        return MAV_STATE_STANDBY if m.preflight_ok() else MAV_STATE_UNINIT

    # -- messages -------------------------------------------------------------------------------
    def heartbeat(self, t_s: float):
        mode = self.flight_mode()
        return self.mav.heartbeat_encode(
            self.vehicle_type,
            MAV_AUTOPILOT_PX4,
            px4_modes.base_mode(mode, self.model.armed),
            px4_modes.custom_mode(mode),
            self.system_status(),
            3,
        )

    def current_mode(self, t_s: float):
        """The mode now, and the user's intention (PX4's src/modules/mavlink/streams/CURRENT_MODE.hpp)."""
        modes = (px4_modes.custom_mode(self.flight_mode()), px4_modes.custom_mode(self.model.mode))
        return development.MAVLink_current_mode_message(0, *modes)

    def current_mode_stream(self, t_s: float):
        """CURRENT_MODE at the stream's pace only when vehicle_status was published since the last (a
        change, or PX4's 2 Hz; None otherwise), as PX4 streams it: a mode held for less than the
        stream's period may never be reported."""
        msg = self.current_mode(t_s)
        modes = (msg.custom_mode, msg.intended_custom_mode)
        if (
            self._mode_sent is not None
            and self._mode_sent[0] == modes
            and t_s < self._mode_sent[1] + STATUS_PERIOD_S
        ):
            return None
        self._mode_sent = (modes, t_s)
        return msg

    def sys_status(self, t_s: float):
        health = SENSORS_HEALTH if self.model.preflight_ok() else SENSORS_HEALTH & ~PREARM_CHECK
        remaining = self.battery_remaining(t_s)
        return self.mav.sys_status_encode(
            SENSORS_PRESENT,
            SENSORS_ENABLED,
            health,
            117,
            self.voltage_mv(t_s),
            -100,
            remaining,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def battery_remaining(self, t_s: float) -> int:
        """About an hour of battery; a battery_critical fault: at PX4's critical level (BAT_CRIT_THR)."""
        remaining = max(0, 100 - int(t_s / 36.0))
        if getattr(self.model, "battery_critical_s", None) is not None:
            remaining = min(remaining, round(100 * self.model.params["BAT_CRIT_THR"]))
        return remaining

    def voltage_mv(self, t_s: float) -> int:
        return int(16200 - 12 * (100 - self.battery_remaining(t_s)))

    def system_time(self, t_s: float):
        return self.mav.system_time_encode(int((self._boot_unix_s + t_s) * 1e6), int(t_s * 1000))

    def _geo(self):
        e = self.model.est
        return ned_to_geo(self.origin, *e.pos_ned_m)

    def gps_raw_int(self, t_s: float):
        g = self._geo()
        v = self.model.est.vel_ned_m_s
        speed = math.hypot(v[0], v[1])
        cog = int(math.degrees(math.atan2(v[1], v[0])) % 360 * 100) if speed > 0.05 else 65535
        return self.mav.gps_raw_int_encode(
            int(t_s * 1e6), 3, int(g.lat_deg * 1e7), int(g.lon_deg * 1e7), int(g.alt_amsl_m * 1000),
            70, 110, int(speed * 100), cog, 10, int(g.alt_amsl_m * 1000), 900, 1780, 400, 0, 0,
        )  # fmt: skip

    def attitude(self, t_s: float):
        e = self.model.est
        r = e.rate_body_rad_s
        return self.mav.attitude_encode(int(t_s * 1000), e.roll_rad, e.pitch_rad, e.yaw_rad, r[0], r[1], r[2])

    def attitude_quaternion(self, t_s: float):
        e = self.model.est
        q = matrix_to_quaternion(euler_to_matrix(e.roll_rad, e.pitch_rad, e.yaw_rad))
        r = e.rate_body_rad_s
        return self.mav.attitude_quaternion_encode(
            int(t_s * 1000), *q, r[0], r[1], r[2], [0.0, 0.0, 0.0, 0.0]
        )

    def local_position_ned(self, t_s: float):
        e = self.model.est
        p, v = e.pos_ned_m, e.vel_ned_m_s
        return self.mav.local_position_ned_encode(int(t_s * 1000), p[0], p[1], p[2], v[0], v[1], v[2])

    def global_position_int(self, t_s: float):
        e = self.model.est
        g = self._geo()
        hdg = int(math.degrees(e.yaw_rad) % 360 * 100) % 36000
        v = e.vel_ned_m_s
        return self.mav.global_position_int_encode(
            int(t_s * 1000), int(g.lat_deg * 1e7), int(g.lon_deg * 1e7), int(g.alt_amsl_m * 1000),
            int((self.model.home_ned_m[2] - e.pos_ned_m[2]) * 1000),  # relative_alt: above home
            int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), hdg,
        )  # fmt: skip

    def vfr_hud(self, t_s: float):
        e = self.model.est
        g = self._geo()
        v = e.vel_ned_m_s
        cmd = getattr(self.model, "attitude_cmd", None)
        throttle = int(100 * cmd.thrust_norm) if cmd is not None else 0
        heading = int(math.degrees(e.yaw_rad) % 360)
        return self.mav.vfr_hud_encode(0.0, math.hypot(v[0], v[1]), heading, throttle, g.alt_amsl_m, -v[2])

    def position_target_local_ned(self, t_s: float):
        sp = getattr(self.model, "position_target", None)
        if sp is None or not self.model.armed:
            return None
        ctrl = self.model.controller
        vel = ctrl.last_vel_sp
        acc = ctrl.last_acc_sp
        return self.mav.position_target_local_ned_encode(
            int(t_s * 1000), 1, 0, *sp.pos_ned_m, *(float(x) for x in vel), *(float(x) for x in acc),
            sp.yaw_rad, sp.yaw_rate_rad_s,
        )  # fmt: skip

    def altitude(self, t_s: float):
        e = self.model.est
        amsl = self.origin.alt_amsl_m - e.pos_ned_m[2]
        return self.mav.altitude_encode(
            int(t_s * 1e6), amsl, amsl, -e.pos_ned_m[2], -e.pos_ned_m[2], e.dist_bottom_m, e.dist_bottom_m
        )

    def distance_sensor(self, t_s: float):
        if self.vehicle_type != MAV_TYPE_QUADROTOR:
            return None
        d = self.model.est.dist_bottom_m
        # MAV_DISTANCE_SENSOR_LASER 0, orientation MAV_SENSOR_ROTATION_PITCH_270 (down) 25
        return self.mav.distance_sensor_encode(
            int(t_s * 1000), 10, 4000, int(min(d, 40.0) * 100), 0, 0, 25, 0
        )

    def battery_status(self, t_s: float):
        cells = [self.voltage_mv(t_s)] + [65535] * 9
        return self.mav.battery_status_encode(
            0, 1, 1, 32767, cells, -100, 0, -1, self.battery_remaining(t_s), 0, 1, [0, 0, 0, 0], 0, 0
        )

    def home(self) -> GeoPoint:
        return ned_to_geo(self.origin, *self.model.home_ned_m)

    def home_position(self, t_s: float):
        h, (x, y, z) = self.home(), self.model.home_ned_m.tolist()
        return self.mav.home_position_encode(
            int(h.lat_deg * 1e7), int(h.lon_deg * 1e7), int(h.alt_amsl_m * 1000), x, y, z,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t_s * 1e6),
        )  # fmt: skip

    def gps_global_origin(self, t_s: float):
        o = self.origin
        return self.mav.gps_global_origin_encode(
            int(o.lat_deg * 1e7), int(o.lon_deg * 1e7), int(o.alt_amsl_m * 1000), int(t_s * 1e6)
        )

    def extended_sys_state(self, t_s: float):
        return self.mav.extended_sys_state_encode(0, int(self.model.landed_state))

    def estimator_status(self, t_s: float):
        return self.mav.estimator_status_encode(
            int(t_s * 1e6), 1023, 0.1, 0.04, 0.02, 0.09, 0.001, math.nan, 0.3, 0.3
        )

    def autopilot_version(self, t_s: float):
        git = [0, 0, 0, 18, 22, 68, 110, 91]
        uid = 5283920058631409231 + self.sysid
        return self.mav.autopilot_version_encode(
            CAPABILITIES, 255, 255, 101854463, 1, git, git, [0] * 8, 0, 0, uid, [0] * 18
        )

    def statustexts(self, severity: int, text: str) -> list:
        """PX4 ends every text with a TAB and splits long ones into 50-byte chunks sharing an id."""
        raw = (text + "\t").encode()
        if len(raw) <= 50:
            return [self.mav.statustext_encode(severity, raw, 0, 0)]
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        return [self.mav.statustext_encode(severity, c, self._statustext_id, k) for k, c in enumerate(chunks)]


STREAMS = {
    "HEARTBEAT": TelemetryEncoder.heartbeat,
    "SYS_STATUS": TelemetryEncoder.sys_status,
    "SYSTEM_TIME": TelemetryEncoder.system_time,
    "GPS_RAW_INT": TelemetryEncoder.gps_raw_int,
    "ATTITUDE": TelemetryEncoder.attitude,
    "ATTITUDE_QUATERNION": TelemetryEncoder.attitude_quaternion,
    "LOCAL_POSITION_NED": TelemetryEncoder.local_position_ned,
    "GLOBAL_POSITION_INT": TelemetryEncoder.global_position_int,
    "VFR_HUD": TelemetryEncoder.vfr_hud,
    "POSITION_TARGET_LOCAL_NED": TelemetryEncoder.position_target_local_ned,
    "ALTITUDE": TelemetryEncoder.altitude,
    "DISTANCE_SENSOR": TelemetryEncoder.distance_sensor,
    "BATTERY_STATUS": TelemetryEncoder.battery_status,
    "HOME_POSITION": TelemetryEncoder.home_position,
    "EXTENDED_SYS_STATE": TelemetryEncoder.extended_sys_state,
    "ESTIMATOR_STATUS": TelemetryEncoder.estimator_status,
    "CURRENT_MODE": TelemetryEncoder.current_mode_stream,  # not streamed unless asked for
}
MESSAGE_IDS = {name: getattr(development, f"MAVLINK_MSG_ID_{name}") for name in STREAMS}
ON_REQUEST = {  # sent when asked for (REQUEST_MESSAGE), not streamed
    "AUTOPILOT_VERSION": TelemetryEncoder.autopilot_version,
    "GPS_GLOBAL_ORIGIN": TelemetryEncoder.gps_global_origin,
}
REQUESTABLE = {**MESSAGE_IDS, **{n: getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in ON_REQUEST}}
# a request is answered whatever the stream last sent
REQUEST_BUILDERS = {**STREAMS, "CURRENT_MODE": TelemetryEncoder.current_mode, **ON_REQUEST}


def unix_now_s() -> float:
    """The wall clock, only for SYSTEM_TIME's epoch (never for simulation time)."""
    return time.time()
