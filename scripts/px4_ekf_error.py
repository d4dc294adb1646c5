"""How far PX4 SITL's estimate is from its truth: the velocity error of PX4's EKF (LOCAL_POSITION_NED)
against SIH's ground truth (HIL_STATE_QUATERNION), on the ground and in offboard flight (a hover,
a sine, a 1.5 m/s descent, a slow descent, a hover). Prints the error per phase and its
correlation time; these set the simulator's estimator error for PX4 SITL's EKF (the landing
benchmark's "PX4 SITL's EKF" row).

    PX4_SITL=/path/to/px4-sitl .venv/bin/python scripts/px4_ekf_error.py [--out samples.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_px4_external import start_px4
from pymavlink import mavutil

FLIGHT = ("hover", "sine", "descend", "slow", "hover2")
OFFBOARD_VELOCITY_MASK = 0x09C7  # velocity + yaw, as MAVSDK's set_velocity_ned


def gcs_link(gcs_port: int, sysid: int):
    """PX4's GCS link, its heartbeat heard, streaming the EKF's estimate (LOCAL_POSITION_NED) and
    SIH's truth (HIL_STATE_QUATERNION) at 50 Hz."""
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=250)
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if m.wait_heartbeat(timeout=10) is None:
        sys.exit("error: no heartbeat from PX4's GCS link")
    for msg_id in (
        mavutil.mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
        mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ):
        m.mav.command_long_send(sysid, 1, 511, 0, msg_id, 20_000, 0, 0, 0, 0, 0)  # SET_MESSAGE_INTERVAL
    return m


def fly(gcs_port: int, sysid: int) -> list[tuple]:
    """The flight, over PX4's GCS link; every EKF and truth velocity sample, stamped on arrival."""
    m = gcs_link(gcs_port, sysid)
    samples: list[tuple] = []

    def phase(seconds: float, label: str, vel=None) -> None:
        t0 = time.monotonic()
        next_hb = next_sp = t0
        while (now := time.monotonic()) < t0 + seconds:
            if now >= next_hb:
                m.mav.heartbeat_send(6, 8, 0, 0, 0)
                next_hb = now + 0.5
            if vel is not None and now >= next_sp:
                vn, ve, vd = vel(now - t0)
                m.mav.set_position_target_local_ned_send(
                    0, sysid, 1, 1, OFFBOARD_VELOCITY_MASK, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0
                )
                next_sp = now + 0.05
            msg = m.recv_match(
                type=["LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"], blocking=True, timeout=0.05
            )
            if msg is None:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                samples.append((time.monotonic(), label, "ekf", msg.vx, msg.vy, msg.vz))
            else:
                samples.append((time.monotonic(), label, "truth", msg.vx / 100, msg.vy / 100, msg.vz / 100))

    def command(cmd: int, *params: float) -> None:
        p = [*params] + [math.nan] * (7 - len(params))
        m.mav.command_long_send(sysid, 1, cmd, 0, *p)

    still = lambda t: (0.0, 0.0, 0.0)  # noqa: E731
    m.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", 6.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    phase(3, "ground")
    command(400, 1, 0, 0, 0, 0, 0, 0)  # arm
    phase(0.5, "ground")
    command(22)  # takeoff
    phase(14, "takeoff")
    phase(2, "pre-offboard", still)
    command(176, 1, 6, 0, 0, 0, 0, 0)  # DO_SET_MODE OFFBOARD
    phase(10, "hover", still)
    phase(
        8, "sine", lambda t: (0.5 * math.sin(2 * math.pi * t / 4), 0.3 * math.cos(2 * math.pi * t / 3), 0.0)
    )
    phase(3, "descend", lambda t: (0.0, 0.0, 1.5))
    phase(6, "slow", lambda t: (0.2 * math.sin(2 * math.pi * t / 3), 0.0, 0.4))
    phase(6, "hover2", still)
    command(21)  # land
    phase(15, "landing")
    return samples


def analyse(samples: list[tuple]) -> None:
    ekf = np.array([(s[0], *s[3:]) for s in samples if s[2] == "ekf"])
    truth = np.array([(s[0], *s[3:]) for s in samples if s[2] == "truth"])
    labels = np.array([s[1] for s in samples if s[2] == "ekf"])
    at_ekf = np.stack([np.interp(ekf[:, 0], truth[:, 0], truth[:, i]) for i in (1, 2, 3)], 1)
    err = ekf[:, 1:] - at_ekf
    print("| phase | samples | error mean N / E / D [m/s] | error sd N / E / D [m/s] |")
    print("|---|---|---|---|")
    for name in ("ground", "takeoff", *FLIGHT, "landing"):
        e = err[labels == name]
        if len(e):
            mean, sd = e.mean(0), e.std(0)
            print(f"| {name} | {len(e)} | {mean[0]:+.2f} / {mean[1]:+.2f} / {mean[2]:+.2f} "
                  f"| {sd[0]:.2f} / {sd[1]:.2f} / {sd[2]:.2f} |")  # fmt: skip
    flying = np.isin(labels, FLIGHT)
    rms = np.sqrt((err[flying] ** 2).mean(0))
    e = err[flying, :2] - err[flying, :2].mean(0)
    dt = float(np.median(np.diff(ekf[flying, 0])))
    times = []
    for axis in (0, 1):
        ac = np.correlate(e[:, axis], e[:, axis], "full")[len(e) - 1 :]
        times.append(int(np.argmax(ac / ac[0] < 1 / math.e)) * dt)
    print(f"\nin offboard flight: rms error N {rms[0]:.2f}, E {rms[1]:.2f}, D {rms[2]:.2f} m/s; "
          f"1/e correlation time N {times[0]:.1f} s, E {times[1]:.1f} s")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--out", type=Path, help="write every sample as JSON")
    args = ap.parse_args()
    if not args.px4_sitl or not Path(args.px4_sitl).is_file():
        sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
    px4 = asyncio.run(start_px4(args.px4_sitl))
    try:
        samples = fly(18570 + int(px4["instance"]), int(px4["sysid"]))
    finally:
        subprocess.run([args.px4_sitl, "stop", px4["pid"]], check=False, capture_output=True)
    if args.out:
        args.out.write_text(json.dumps(samples))
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, check=False, capture_output=True, text=True).stdout.strip()
    print(f"commit {commit}, {platform.machine()}, {os.cpu_count()} cores, PX4 SITL (SIH) alone\n")
    analyse(samples)


if __name__ == "__main__":
    main()
