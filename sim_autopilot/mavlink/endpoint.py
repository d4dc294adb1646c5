"""One emulated PX4 system on MAVLink: decode what arrives, call the model, encode what PX4 sends.

No behaviour lives here: every decision (accept or refuse, which mode, what failsafe) is the
model's. Garbage (undecodable bytes, bad CRCs, unknown messages, wrong target ids) is ignored and
counted; a datagram is parsed on its own, so one bad datagram cannot spoil the next.
"""

from __future__ import annotations

import logging
import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from ..geo import geo_to_ned
from ..modes import CommandResult, Severity, StatusText
from ..params import ParamType
from ..setpoints import OffboardSetpoint, SetpointFrame
from . import px4_modes
from .telemetry import REQUEST_BUILDERS, REQUESTABLE, STREAMS, TelemetryEncoder

log = logging.getLogger(__name__)

AUTOPILOT_COMPONENT = 1
FORCE_DISARM_MAGIC = 21196
# PX4 sent GPS_GLOBAL_ORIGIN once by itself, 1.13-1.14 s after boot (its EKF setting the origin), in
# each recorded PX4 SITL boot (3 of 5; tests/data/px4_sih/facts.md); after that only when asked
ORIGIN_SET_S = 1.14

# SET_POSITION_TARGET_* type_mask bits (POSITION_TARGET_TYPEMASK)
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048

FRAMES = {
    mavlink.MAV_FRAME_LOCAL_NED: SetpointFrame.LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED: SetpointFrame.LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED: SetpointFrame.BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED: SetpointFrame.BODY_NED,
}
ID_TO_NAME = {v: k for k, v in REQUESTABLE.items()}
TARGETED = {
    "COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET", "SET_MODE", "SET_ATTITUDE_TARGET",
}  # fmt: skip

# PX4's VEHICLE_CMD_NAV_PRECLAND (msg/VehicleCommand.msg), which its commander takes over MAVLink
# as AUTO.PRECLAND (src/modules/commander/Commander.cpp); MAVLink's common.xml names 23
# MAV_CMD_NAV_LAND_LOCAL
PX4_CMD_NAV_PRECLAND = 23


def _pick(
    mask: int, bits: tuple[int, int, int], values: tuple[float, float, float]
) -> tuple[float, float, float]:
    return tuple(math.nan if mask & b else float(v) for b, v in zip(bits, values, strict=True))


def decode_setpoint(msg) -> OffboardSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> OffboardSetpoint (None: a frame PX4 does not take)."""
    frame = FRAMES.get(msg.coordinate_frame)
    if frame is None:
        return None
    m = msg.type_mask
    return OffboardSetpoint(
        frame=frame,
        pos_m=_pick(m, (IGNORE_X, IGNORE_Y, IGNORE_Z), (msg.x, msg.y, msg.z)),
        vel_m_s=_pick(m, (IGNORE_VX, IGNORE_VY, IGNORE_VZ), (msg.vx, msg.vy, msg.vz)),
        acc_m_s2=_pick(m, (IGNORE_AX, IGNORE_AY, IGNORE_AZ), (msg.afx, msg.afy, msg.afz)),
        yaw_rad=math.nan if m & IGNORE_YAW else float(msg.yaw),
        yaw_rate_rad_s=math.nan if m & IGNORE_YAW_RATE else float(msg.yaw_rate),
    )


def param_to_wire(value: float, ptype: ParamType) -> float:
    """PX4 advertises PARAM_ENCODE_BYTEWISE: an INT32 travels as its bytes read as a float."""
    if ptype is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def param_from_wire(value: float, ptype: ParamType) -> float:
    if ptype is ParamType.INT32:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


@dataclass
class Stream:
    interval_s: float
    next_s: float = 0.0


@dataclass
class EndpointStats:
    counters: Counter = field(default_factory=Counter)
    # when recording: each setpoint's arrival at the socket (the kernel's stamp where the OS gives
    # one) and when the simulator's loop read it, host monotonic clock (s)
    setpoint_rx_s: list[float] = field(default_factory=list)
    setpoint_read_s: list[float] = field(default_factory=list)
    # every command and mode request: (simulation time s, what, the sender's system id)
    command_log: list[tuple[float, str, int]] = field(default_factory=list)
    last_setpoint_s: float | None = None  # simulation time of the latest offboard setpoint


class VehicleEndpoint:
    def __init__(
        self,
        encoder: TelemetryEncoder,
        rates_hz: dict[str, float],
        record_setpoints: bool = False,
        silent: Callable[[float], bool] = lambda t_s: False,
    ):
        self.enc = encoder
        self.model = encoder.model
        self.sysid = encoder.sysid
        self.default_rates = dict(rates_hz)
        self.streams = {n: Stream(1.0 / r) for n, r in rates_hz.items() if r > 0 and n in STREAMS}
        self.stats = EndpointStats()
        self.record_setpoints = record_setpoints
        self._origin_sent = False
        self.silent = silent  # t_s -> whether its link is lost then (the world's link_loss faults)

    # -- outgoing -------------------------------------------------------------------------------
    def due(self, t_s: float) -> list[bytes]:
        """Every message due at simulation time t_s, plus STATUSTEXTs."""
        if self.silent(t_s):
            self.model.outbox.clear()  # a lost link loses its STATUSTEXTs too
            self.stats.counters["blacked_out_ticks"] += 1
            return []
        out: list[bytes] = []  # PX4's HEARTBEAT keeps its 1 Hz whatever changes (HEARTBEAT.hpp)
        if not self._origin_sent and t_s >= ORIGIN_SET_S:  # once by itself, then on request
            self._origin_sent = True
            out.append(self.enc.pack(self.enc.gps_global_origin(t_s)))
        for name, s in self.streams.items():
            if t_s + 1e-9 >= s.next_s:
                s.next_s = max(s.next_s + s.interval_s, t_s)  # skip, not burst, when late
                msg = STREAMS[name](self.enc, t_s)
                if msg is not None:
                    out.append(self.enc.pack(msg))
        while self.model.outbox:
            st = self.model.outbox.popleft()
            out.extend(self.enc.pack(m) for m in self.enc.statustexts(int(st.severity), st.text))
        return out

    # -- incoming -------------------------------------------------------------------------------
    def receive(
        self, data: bytes, t_s: float, host_time_s: float, read_time_s: float | None = None
    ) -> list[bytes]:
        """Handle one datagram; return the replies (acks, requested messages) for its sender.

        ``host_time_s``: when it arrived; ``read_time_s``: when it was read (default: on arrival)."""
        arrival = (host_time_s, host_time_s if read_time_s is None else read_time_s)
        c = self.stats.counters
        c["datagrams"] += 1
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed frames even when robust
            c["undecodable"] += 1
            return []
        replies: list[bytes] = []
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                c["bad_data"] += 1
                continue
            if kind.startswith("UNKNOWN"):
                c["unknown_message"] += 1
                continue
            if kind in TARGETED and not self._for_me(msg):
                c["wrong_target"] += 1
                continue
            try:
                replies.extend(self._dispatch(kind, msg, t_s, arrival))
            except (ValueError, OverflowError, TypeError, struct.error) as err:
                c["rejected"] += 1
                log.debug("rejected %s: %s", kind, err)
        return replies

    def _for_me(self, msg) -> bool:
        if msg.target_system not in (0, self.sysid):
            return False
        comp = getattr(msg, "target_component", 0)
        return comp in (0, AUTOPILOT_COMPONENT)

    def _dispatch(self, kind: str, msg, t_s: float, arrival: tuple[float, float]) -> list[bytes]:
        c = self.stats.counters
        c[f"rx_{kind}"] += 1
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS and hasattr(self.model, "gcs_heartbeat"):
                self.model.gcs_heartbeat()  # PX4's data-link-loss failsafe watches these
            return []
        if kind == "MANUAL_CONTROL":
            if msg.target in (0, self.sysid) and hasattr(self.model, "manual_control"):
                self.model.manual_control()
            return []
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            sp = decode_setpoint(msg)
            if sp is None:
                c["unsupported_frame"] += 1
                return []
            self.model.offboard_setpoint(sp)
            self.stats.last_setpoint_s = t_s
            if self.record_setpoints:
                self.stats.setpoint_rx_s.append(arrival[0])
                self.stats.setpoint_read_s.append(arrival[1])
            return []
        if kind == "LANDING_TARGET":
            return self._landing_target(msg)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, kind == "COMMAND_INT", t_s)
        if kind == "SET_MODE":
            self.stats.command_log.append((t_s, "SET_MODE", msg.get_srcSystem()))
            mode = px4_modes.mode_from_custom(msg.custom_mode)
            result = self.model.set_mode(mode) if mode else CommandResult.UNSUPPORTED
            return [self._ack(mavlink.MAV_CMD_DO_SET_MODE, result, msg)]
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(i) for i in range(len(self.model.params.names()))]
        if kind == "PARAM_REQUEST_READ":
            return self._param_read(msg)
        if kind == "PARAM_SET":
            return self._param_set(msg)
        if kind == "PING":
            if msg.target_system == 0:  # a request: answer it
                return [
                    self.enc.pack(
                        self.enc.mav.ping_encode(
                            msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                        )
                    )
                ]
            return []
        if kind == "TIMESYNC":
            if msg.tc1 == 0:
                return [self.enc.pack(self.enc.mav.timesync_encode(int(t_s * 1e9), msg.ts1))]
            return []
        c["ignored"] += 1
        return []

    def _landing_target(self, msg) -> list[bytes]:
        """PX4's handle_message_landing_target (src/modules/mavlink/mavlink_receiver.cpp): with
        position_valid, MAV_FRAME_LOCAL_NED only (another frame is refused, said critically); without
        it, the angles as an irlock_report (target number, distance and sizes unused here)."""
        if not hasattr(self.model, "landing_target_local"):
            self.stats.counters["ignored"] += 1
            return []
        if getattr(msg, "position_valid", 0):
            if msg.frame != mavlink.MAV_FRAME_LOCAL_NED:
                self.stats.counters["unsupported_frame"] += 1
                text = f"landing target: coordinate frame {msg.frame} unsupported"
                self.model.outbox.append(StatusText(Severity.CRITICAL, text))
                return []
            self.model.landing_target_local((msg.x, msg.y, msg.z))
            return []
        self.model.landing_target_angles(msg.angle_x, msg.angle_y)
        return []

    def _ack(self, command: int, result: CommandResult, msg) -> bytes:
        ack = self.enc.mav.command_ack_encode(
            command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        return self.enc.pack(ack)

    def _command(self, msg, is_int: bool, t_s: float) -> list[bytes]:
        cmd = msg.command
        entry = mavlink.enums["MAV_CMD"].get(cmd)
        name = entry.name if entry else str(cmd)
        self.stats.counters[f"command {name}"] += 1  # what the vehicle was asked
        self.stats.command_log.append((t_s, name, msg.get_srcSystem()))
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            x, y, z = msg.x / 1e7, msg.y / 1e7, msg.z
        else:
            x, y, z = msg.param5, msg.param6, msg.param7
        model = self.model
        extra: list[bytes] = []
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = model.arm() if p[0] == 1 else model.disarm(force=p[1] == FORCE_DISARM_MAGIC)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = model.takeoff(z, self.enc.home().alt_amsl_m)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result = model.land()
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = model.return_to_launch()
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = px4_modes.mode_from_main_sub(int(p[1]), int(p[2] if not math.isnan(p[2]) else 0))
            result = model.set_mode(mode) if mode else CommandResult.UNSUPPORTED
        elif cmd == PX4_CMD_NAV_PRECLAND and hasattr(model, "precision_land"):
            result = model.precision_land()
        elif cmd == mavlink.MAV_CMD_DO_REPOSITION:
            result = self._reposition(x, y, z, p[3])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = ID_TO_NAME.get(int(p[0]))
            if name is None:
                result = CommandResult.DENIED
            else:
                result = CommandResult.ACCEPTED
                built = REQUEST_BUILDERS[name](self.enc, t_s)
                extra = [self.enc.pack(built)] if built is not None else []
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = CommandResult.ACCEPTED
            extra = [self.enc.pack(self.enc.autopilot_version(t_s))]
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0]), p[1], t_s)
        else:
            result = CommandResult.UNSUPPORTED
            self.stats.counters["unsupported_command"] += 1
        return [self._ack(cmd, result, msg), *extra]

    def _reposition(self, lat: float, lon: float, alt: float, yaw_deg: float) -> CommandResult:
        cur = self.model.est.pos_ned_m
        if math.isnan(lat) or math.isnan(lon):
            n, e = cur[0], cur[1]
        else:
            n, e, _ = geo_to_ned(self.enc.origin, lat, lon, 0.0)
        d = cur[2] if math.isnan(alt) else self.enc.origin.alt_amsl_m - alt
        yaw = math.nan if math.isnan(yaw_deg) else math.radians(yaw_deg)
        return self.model.goto((n, e, d), yaw)

    def _set_interval(self, msg_id: int, interval_us: float, t_s: float) -> CommandResult:
        name = ID_TO_NAME.get(msg_id)
        if name == "HEARTBEAT":
            return CommandResult.FAILED  # PX4: the heartbeat rate is fixed
        if name not in STREAMS:
            return CommandResult.DENIED
        if interval_us == -1:
            self.streams.pop(name, None)
        elif interval_us == 0:
            rate = self.default_rates.get(name, 0)
            if rate > 0:
                self.streams[name] = Stream(1.0 / rate, t_s)
        elif interval_us > 0:
            self.streams[name] = Stream(max(interval_us / 1e6, 0.001), t_s)
        else:
            return CommandResult.DENIED
        return CommandResult.ACCEPTED

    # -- parameters -----------------------------------------------------------------------------
    def _param_value(self, index: int) -> bytes:
        params = self.model.params
        names = params.names()
        name = names[index]
        ptype = params.type_of(name)
        value = param_to_wire(params[name], ptype)
        return self.enc.pack(
            self.enc.mav.param_value_encode(name.encode(), value, int(ptype), len(names), index)
        )

    def _param_index(self, param_id) -> int | None:
        name = param_id.decode(errors="replace") if isinstance(param_id, bytes) else str(param_id)
        name = name.rstrip("\x00")
        names = self.model.params.names()
        return names.index(name) if name in names else None

    def _param_read(self, msg) -> list[bytes]:
        names = self.model.params.names()
        index = msg.param_index if 0 <= msg.param_index < len(names) else self._param_index(msg.param_id)
        if index is None:
            self.stats.counters["unknown_param"] += 1
            return []
        return [self._param_value(index)]

    def _param_set(self, msg) -> list[bytes]:
        index = self._param_index(msg.param_id)
        if index is None:
            self.stats.counters["unknown_param"] += 1
            return []
        params = self.model.params
        name = params.names()[index]
        value = param_from_wire(msg.param_value, params.type_of(name))
        if not math.isfinite(value):
            raise ValueError(f"non-finite value for {name}")
        params.set(name, value)
        reload = getattr(self.model, "reload_params", None)
        if reload is not None:
            reload()
        return [self._param_value(index)]
