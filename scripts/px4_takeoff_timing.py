"""PX4 SITL's takeoff, timed with nothing else running: arm, 1.5 s, NAV_TAKEOFF to MIS_TAKEOFF_ALT
(7 m) over PX4's GCS link. Prints per run the time from the takeoff command to Hold (the HEARTBEAT's
mode, 1 Hz: up to 1 s late), to the truth's liftoff (HIL_STATE_QUATERNION above 0.1 m), and to
10 % and 80 % of the climb (the truth), and the EKF's height at Hold. These set the simulator's
takeoff (sim_autopilot/px4_model.py, tests/test_px4_model.py).

    PX4_SITL=/path/to/px4-sitl .venv/bin/python scripts/px4_takeoff_timing.py [--runs 2]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from bench_px4_external import start_px4
from px4_ekf_error import gcs_link
from pymavlink import mavutil

TAKEOFF_M = 7.0
ARMABLE_AFTER_S = 12.0  # after PX4's boot: its preflight checks pass


def one_run(script: str) -> str:
    px4 = asyncio.run(start_px4(script))
    try:
        sysid = int(px4["sysid"])
        m = gcs_link(18570 + int(px4["instance"]), sysid)
        m.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", TAKEOFF_M, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        until = time.monotonic() + ARMABLE_AFTER_S
        while time.monotonic() < until:
            m.recv_match(blocking=True, timeout=0.1)
        m.mav.command_long_send(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
        t_arm = next_hb = time.monotonic()
        t_takeoff = None
        modes, ekf, truth = [], [], []  # (t, custom_mode), (t, EKF height), (t, truth height)
        while time.monotonic() < t_arm + 22.0:
            now = time.monotonic()
            if now >= next_hb:
                m.mav.heartbeat_send(
                    mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                next_hb = now + 0.5
            if t_takeoff is None and now > t_arm + 1.5:
                m.mav.command_long_send(sysid, 1, 22, 0, *([math.nan] * 7))  # NAV_TAKEOFF, MIS_TAKEOFF_ALT
                t_takeoff = now
            kinds = ["HEARTBEAT", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"]
            msg = m.recv_match(type=kinds, blocking=True, timeout=0.05)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                modes.append((now, msg.custom_mode))
            elif kind == "LOCAL_POSITION_NED":
                ekf.append((now, -msg.z))
            else:
                truth.append((now, msg.alt / 1000.0))
    finally:
        subprocess.run([script, "stop", px4["pid"]], check=False, capture_output=True)
    ekf0 = ekf[0][1]
    ground = truth[0][1]
    hold = next(t for t, cm in modes if t > t_takeoff and cm >> 24 == 3)  # AUTO.LOITER
    lift = next(t for t, h in truth if t > t_takeoff and h - ground > 0.1)
    p10, p80 = (next(t for t, h in truth if t > t_takeoff and h - ground > f * TAKEOFF_M) for f in (0.1, 0.8))
    h_hold = next(h for t, h in ekf if t >= hold) - ekf0
    return (
        f"takeoff -> Hold {hold - t_takeoff:.2f} s, liftoff {lift - t_takeoff:.2f} s, "
        f"10 % {p10 - t_takeoff:.2f} s, 80 % {p80 - t_takeoff:.2f} s (10 -> 80 %: {p80 - p10:.2f} s), "
        f"EKF height at Hold {h_hold:.2f} m"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--runs", type=int, default=2)
    args = ap.parse_args()
    if not args.px4_sitl or not Path(args.px4_sitl).is_file():
        sys.exit("error: give the px4-sitl script with --px4-sitl or PX4_SITL")
    for k in range(1, args.runs + 1):
        print(f"run {k}: {one_run(args.px4_sitl)}", flush=True)


if __name__ == "__main__":
    main()
