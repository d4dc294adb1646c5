"""External-UAV mode: the UAV is a real PX4 (SITL with SIH physics); the simulator serves the UGV
and the UAV's downward camera, and judges the touchdown.

PX4 with SIH streams its ground truth as HIL_STATE_QUATERNION (PX4's
``src/modules/mavlink/streams/HIL_STATE_QUATERNION.hpp`` reads the ``vehicle_*_groundtruth``
topics SIH publishes), requested here at 100 Hz with MAV_CMD_SET_MESSAGE_INTERVAL over PX4's GCS
link. PX4 main of 2025-02 (the SITL these figures come from) leaves the message's ``time_usec`` at
0, so each sample is stamped on arrival (loopback:
well under a millisecond) and put on PX4's boot clock through ATTITUDE's ``time_boot_ms``
(``BootClock``: the least delays, and the drift of PX4 SITL's clock). The camera renders from the
truth interpolated to each capture instant and stamps the frame on PX4's boot clock, as the lander
expects of the simulator's frames.

SIH's ground is flat and knows nothing of the UGV: the deck is at ground level (a moving landing
pad). The first sample, with the UAV standing on the pad, is the world's home. PX4 flies itself;
nothing here commands it. The link sends a GCS heartbeat of its own system id (``GCS_SYSID``).
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import logging
import math
import re
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .errors import SimError
from .geo import GeoPoint, geo_to_ned
from .mavlink import px4_modes
from .multicopter import Contact, MulticopterTruth, Surface
from .rotation import tilt_deg

log = logging.getLogger(__name__)

GCS_SYSID, GCS_COMPID = 245, mavlink.MAV_COMP_ID_MISSIONPLANNER  # not QGroundControl's 255
TRUTH_HZ = 100.0
ATTITUDE_HZ = 50.0
REQUEST_EVERY_S = 1.0  # heartbeat, and the stream requests until the truth flows
KEEP_S = 2.0  # samples kept for interpolation
MAX_EXTRAPOLATE_S = 0.05  # a capture after the newest sample: dead-reckoned this far at most
CONTACT_HEIGHT_M = 0.05  # the truth this close to the ground (SIH's contact) is a touchdown ...
LIFTOFF_HEIGHT_M = 0.10  # ... and this far above it, airborne again
_URL = re.compile(r"^udpout:(?P<host>[^:]+):(?P<port>\d{1,5})$")


def parse_external_url(url: str) -> tuple[str, int]:
    """``udpout:HOST:PORT``: PX4's GCS link (px4-sitl instance N: udpout:127.0.0.1:<18570+N>)."""
    m = _URL.match(url.strip())
    if not m or not 0 < int(m["port"]) < 65536:
        raise SimError(
            f"--external-uav {url!r}: expected udpout:HOST:PORT (PX4's GCS link, e.g. udpout:127.0.0.1:18571)"
        )
    return m["host"], int(m["port"])


@dataclass(frozen=True, slots=True)
class TruthSample:
    recv_s: float  # host monotonic at arrival
    lat_deg: float
    lon_deg: float
    alt_m: float
    quat_wxyz: tuple[float, float, float, float]
    rate_body_rad_s: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


def quat_to_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Body -> NED rotation of a unit quaternion (w, x, y, z), Hamilton convention (MAVLink's)."""
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


class BootClock:
    """PX4's boot clock on the host's monotonic one, from ATTITUDE's ``time_boot_ms`` as it arrives.

    Offset = arrival - stamp: its least-delayed value is the clock offset, and it drifts (PX4 SITL's
    clock runs about 2 % slower than the wall clock on this machine). So: the least offset in each
    of ``bins`` slices of the last ``window_s``, a straight line through those, read at the time
    asked for."""

    def __init__(self, window_s: float = 2.0, bins: int = 8):
        self.window_s = window_s
        self.bin_s = window_s / bins
        self._samples: deque[tuple[float, float]] = deque()  # (host s, host - boot s)
        self._fit: tuple[float, float, float] | None = None  # t0, offset at t0, drift (s/s)

    @property
    def known(self) -> bool:
        return bool(self._samples)

    def add(self, host_s: float, boot_s: float) -> None:
        self._samples.append((host_s, host_s - boot_s))
        while host_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        self._fit = None

    def boot_time_s(self, host_s: float) -> float:
        """``host_s`` on PX4's boot clock (call ``known`` first)."""
        if self._fit is None:
            self._fit = self._line()
        t0, off0, drift = self._fit
        return host_s - (off0 + drift * (host_s - t0))

    def _line(self) -> tuple[float, float, float]:
        lows: dict[int, tuple[float, float]] = {}
        t_first = self._samples[0][0]
        for t, off in self._samples:
            k = int((t - t_first) / self.bin_s)
            if k not in lows or off < lows[k][1]:
                lows[k] = (t, off)
        pts = list(lows.values())
        if len(pts) < 2:
            return pts[0][0], pts[0][1], 0.0
        tm = sum(t for t, _ in pts) / len(pts)
        om = sum(o for _, o in pts) / len(pts)
        var = sum((t - tm) ** 2 for t, _ in pts)
        drift = sum((t - tm) * (o - om) for t, o in pts) / var if var > 0 else 0.0
        return tm, om, drift


class GroundTruthLink(asyncio.DatagramProtocol):
    """PX4's GCS link, read for the UAV's ground truth, its boot clock, arming and mode."""

    def __init__(self, host: str, port: int, sysid: int | None = None):
        self.peer = (host, port)
        self.sysid = sysid  # PX4's system id: given, or the first PX4 autopilot heard
        self.samples: list[TruthSample] = []
        self.boot_clock = BootClock()
        self.armed = False
        self.custom_mode: int | None = None
        self._mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task | None = None
        self._first = asyncio.Event()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(lambda: self, remote_addr=self.peer)
        self._task = asyncio.create_task(self._keepalive())

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._transport is not None:
            self._transport.close()

    async def first_sample(self, timeout_s: float) -> TruthSample:
        try:
            await asyncio.wait_for(self._first.wait(), timeout_s)
        except TimeoutError:
            raise SimError(
                f"no ground truth (HIL_STATE_QUATERNION) from PX4 at udpout:{self.peer[0]}:{self.peer[1]} "
                f"within {timeout_s:.0f} s: is it PX4 SITL with SIH, and is that its GCS port (18570+N)?"
            ) from None
        return self.samples[0]

    def _send(self, msg) -> None:
        if self._transport is not None:
            with contextlib.suppress(OSError):  # nobody listening yet: UDP drops it
                self._transport.sendto(msg.pack(self._mav))

    def _request(self, msg_id: int, rate_hz: float) -> None:
        target = self.sysid or 0
        self._send(mavlink.MAVLink_command_long_message(
            target, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0
        ))  # fmt: skip

    async def _keepalive(self) -> None:
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )
        while True:
            self._send(hb)
            now = time.monotonic()
            if not self.samples or now - self.samples[-1].recv_s > 0.5:
                self._request(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, TRUTH_HZ)
            if not self.boot_clock.known:
                self._request(mavlink.MAVLINK_MSG_ID_ATTITUDE, ATTITUDE_HZ)
            await asyncio.sleep(REQUEST_EVERY_S)

    def datagram_received(self, data: bytes, addr) -> None:
        now = time.monotonic()
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            return  # garbage: the next datagram may be fine
        for msg in msgs:
            src = msg.get_srcSystem()
            kind = msg.get_type()
            px4 = kind == "HEARTBEAT" and msg.autopilot == mavlink.MAV_AUTOPILOT_PX4
            if px4 and msg.get_srcComponent() == 1:
                if self.sysid is None:
                    self.sysid = src
                    log.info("external UAV: PX4 system %d", src)
                if src == self.sysid:
                    self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.custom_mode = msg.custom_mode
            if src != self.sysid:
                continue
            if kind == "ATTITUDE":
                self.boot_clock.add(now, msg.time_boot_ms / 1000.0)
            elif kind == "HIL_STATE_QUATERNION":
                self._add(now, msg)

    def _add(self, now: float, msg) -> None:
        q = tuple(float(v) for v in msg.attitude_quaternion)
        self.samples.append(TruthSample(
            now, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, q,
            (msg.rollspeed, msg.pitchspeed, msg.yawspeed), (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
        ))  # fmt: skip
        while now - self.samples[0].recv_s > KEEP_S:
            self.samples.pop(0)
        self._first.set()


class ExternalUav:
    """The UAV's place in the world, for a PX4 that flies itself: its truth follows PX4's ground
    truth (``control_step``), and ``step`` tells touchdowns and lift-offs from it (SIH's ground)."""

    attitude_cmd = None  # nothing here commands PX4

    def __init__(self, link: GroundTruthLink, home: GeoPoint, clock: Callable[[], float] = time.monotonic):
        self.link = link
        self.home = home
        self.clock = clock  # the host's monotonic clock, the samples' arrival stamps
        self.origin_ned_m = np.zeros(3)
        self.truth = MulticopterTruth()
        self.truth_time_s = 0.0  # PX4's boot time of the truth in use (the camera's capture stamp)
        self._synced = False

    @property
    def armed(self) -> bool:
        return self.link.armed

    @property
    def nav_mode(self) -> str:
        custom = self.link.custom_mode
        mode = px4_modes.mode_from_custom(custom) if custom is not None else None
        return str(mode) if mode is not None else f"custom_mode {custom}"

    @property
    def truth_fresh(self) -> bool:
        """The truth in use is PX4's of at most MAX_EXTRAPOLATE_S ago: a camera may render it (a
        stalled stream would freeze the UAV in the picture while the UGV drives on)."""
        s = self.link.samples
        return self._synced and bool(s) and self.clock() - s[-1].recv_s <= MAX_EXTRAPOLATE_S

    def control_step(self, t_s: float, dt_s: float) -> None:
        link = self.link
        if not link.samples or not link.boot_clock.known:
            return  # the truth stays where it was (at home, on the pad) until PX4's clock is known
        recv = self.clock()
        samples = link.samples
        newest = samples[-1]
        at = min(recv, newest.recv_s + MAX_EXTRAPOLATE_S)
        i = bisect.bisect_right([s.recv_s for s in samples], at)
        a, b = samples[max(i - 1, 0)], samples[min(i, len(samples) - 1)]
        f = 0.0 if b.recv_s <= a.recv_s else min(max((at - a.recv_s) / (b.recv_s - a.recv_s), 0.0), 1.0)
        pa = np.array(geo_to_ned(self.home, a.lat_deg, a.lon_deg, a.alt_m))
        pb = np.array(geo_to_ned(self.home, b.lat_deg, b.lon_deg, b.alt_m))
        va, vb = np.array(a.vel_ned_m_s), np.array(b.vel_ned_m_s)
        tr = self.truth
        tr.pos_ned_m = pa + f * (pb - pa) + (va * (at - a.recv_s) if a is b else 0.0)
        tr.vel_ned_m_s = va + f * (vb - va)
        qa, qb = np.array(a.quat_wxyz), np.array(b.quat_wxyz)
        if float(qa @ qb) < 0:
            qb = -qb  # the same rotation: interpolate the short way
        tr.rot = quat_to_matrix(*(qa + f * (qb - qa)))
        ra, rb = np.array(a.rate_body_rad_s), np.array(b.rate_body_rad_s)
        tr.rate_body_rad_s = ra + f * (rb - ra)
        self.truth_time_s = link.boot_clock.boot_time_s(at)
        self._synced = True

    def step(self, dt: float, cmd, wind_ned_m_s, surface: Surface) -> Contact | None:
        """A touchdown when the truth comes down to the surface under it, a lift-off when it leaves."""
        tr = self.truth
        tr.surface = surface
        if not self._synced:
            return None
        height = surface.down_m - tr.pos_ned_m[2]
        if tr.grounded and height > LIFTOFF_HEIGHT_M:
            tr.grounded = False
        elif not tr.grounded and height < CONTACT_HEIGHT_M:
            tr.grounded = True
            rel = tuple(float(v - s) for v, s in zip(tr.vel_ned_m_s, surface.vel_ned_m_s, strict=True))
            return Contact(surface, rel, tilt_deg(float(tr.rot[2, 2])))
        return None
