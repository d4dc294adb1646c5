"""The ground vehicle's truth: a differential-drive body (Clearpath Husky A200 by default) and
its scripted motion. Positions in local NED (m), heading from north (rad), speeds along the body x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .rotation import wrap_pi


@dataclass(frozen=True, slots=True)
class UgvShape:
    length_m: float = 0.990
    width_m: float = 0.670
    height_m: float = 0.390  # top of the deck above the ground
    max_speed_m_s: float = 1.0
    max_accel_m_s2: float = 1.0
    max_yaw_rate_rad_s: float = 2.0
    max_yaw_accel_rad_s2: float = 3.0


@dataclass
class UgvBody:
    shape: UgvShape
    north_m: float = 0.0
    east_m: float = 0.0
    heading_rad: float = 0.0
    speed_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    distance_m: float = 0.0

    def step(
        self,
        dt: float,
        speed_cmd_m_s: float,
        yaw_rate_cmd_rad_s: float,
        accel_m_s2: float | None = None,
        brake_m_s2: float | None = None,
    ):
        """Track the commanded forward speed and yaw rate within the drive's limits (a brake: at its
        own deceleration)."""
        s = self.shape
        speed_cmd = min(max(speed_cmd_m_s, -s.max_speed_m_s), s.max_speed_m_s)
        rate_cmd = min(max(yaw_rate_cmd_rad_s, -s.max_yaw_rate_rad_s), s.max_yaw_rate_rad_s)
        acc = (
            brake_m_s2 if brake_m_s2 is not None else min(accel_m_s2 or s.max_accel_m_s2, s.max_accel_m_s2)
        ) * dt
        self.speed_m_s += min(max(speed_cmd - self.speed_m_s, -acc), acc)
        yacc = s.max_yaw_accel_rad_s2 * dt
        self.yaw_rate_rad_s += min(max(rate_cmd - self.yaw_rate_rad_s, -yacc), yacc)
        self.heading_rad = wrap_pi(self.heading_rad + self.yaw_rate_rad_s * dt)
        self.north_m += self.speed_m_s * math.cos(self.heading_rad) * dt
        self.east_m += self.speed_m_s * math.sin(self.heading_rad) * dt
        self.distance_m += abs(self.speed_m_s) * dt

    @property
    def vel_ned_m_s(self) -> tuple[float, float, float]:
        return (self.speed_m_s * math.cos(self.heading_rad), self.speed_m_s * math.sin(self.heading_rad), 0.0)

    def contains(self, north_m: float, east_m: float) -> bool:
        """Is the point over the deck (the top plate's rectangle)?"""
        dn, de = north_m - self.north_m, east_m - self.east_m
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        along, across = c * dn + s * de, -s * dn + c * de
        return abs(along) <= self.shape.length_m / 2 and abs(across) <= self.shape.width_m / 2

    def clearance_m(self, north_m: float, east_m: float) -> float:
        """From the point to the UGV's footprint (its deck's rectangle), horizontally; 0 over it."""
        dn, de = north_m - self.north_m, east_m - self.east_m
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        along, across = c * dn + s * de, -s * dn + c * de
        return math.hypot(
            max(abs(along) - self.shape.length_m / 2, 0.0), max(abs(across) - self.shape.width_m / 2, 0.0)
        )

    def deck_point_ned(self, forward_m: float, right_m: float) -> tuple[float, float]:
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return self.north_m + c * forward_m - s * right_m, self.east_m + s * forward_m + c * right_m


@dataclass(frozen=True, slots=True)
class DriveCommand:
    speed_m_s: float
    yaw_rate_rad_s: float
    accel_m_s2: float | None = None
    brake_m_s2: float | None = None  # a brake at this deceleration, beyond the drive's own limit


class ScriptRunner:
    """Plays a list of motion segments (``world_file`` types) against the body, in order."""

    WAYPOINT_RADIUS_M = 0.5
    HEADING_GAIN = 1.5

    def __init__(self, segments: list, loop: bool = False):
        self.segments = list(segments)
        self.loop = loop
        self.index = 0
        self._seg_start_s: float | None = None
        self._wp_index = 0
        self.done = not self.segments

    def command(self, t_s: float, body: UgvBody) -> DriveCommand:
        while not self.done:
            seg = self.segments[self.index]
            if self._seg_start_s is None:
                self._seg_start_s = t_s
                self._wp_index = 0
            cmd = self._segment_command(seg, t_s - self._seg_start_s, body)
            if cmd is not None:
                return cmd
            self.index += 1
            self._seg_start_s = None
            if self.index >= len(self.segments):
                if self.loop:
                    self.index = 0
                else:
                    self.done = True
        return DriveCommand(0.0, 0.0)

    def _segment_command(self, seg, elapsed_s: float, body: UgvBody) -> DriveCommand | None:
        kind = seg.type
        if kind == "constant":
            return DriveCommand(seg.speed_m_s, 0.0) if elapsed_s < seg.duration_s else None
        if kind == "turn":
            return (
                DriveCommand(seg.speed_m_s, math.radians(seg.rate_deg_s))
                if elapsed_s < seg.duration_s
                else None
            )
        if kind == "stop":
            return DriveCommand(0.0, 0.0) if elapsed_s < seg.duration_s else None
        if kind == "accelerate":
            if abs(body.speed_m_s - seg.to_speed_m_s) < 1e-3 and elapsed_s > 0:
                return None
            return DriveCommand(seg.to_speed_m_s, 0.0, seg.accel_m_s2)
        if kind == "waypoints":
            while self._wp_index < len(seg.points):
                n, e = seg.points[self._wp_index]
                dn, de = n - body.north_m, e - body.east_m
                if math.hypot(dn, de) > self.WAYPOINT_RADIUS_M:
                    err = wrap_pi(math.atan2(de, dn) - body.heading_rad)
                    speed = seg.speed_m_s * max(math.cos(err), 0.0)
                    return DriveCommand(speed, self.HEADING_GAIN * err)
                self._wp_index += 1
            return None
        raise ValueError(f"unknown segment type {kind!r}")
