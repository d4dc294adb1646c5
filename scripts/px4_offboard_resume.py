"""What real PX4 does when an offboard setpoint stream stops and comes back: the offboard-loss
failsafe (COM_OBL_RC_ACT 5, Hold) and its end. Flies PX4 SITL (SIH) with pymavlink alone: arm, take
off to 3 m, stream zero-velocity setpoints at 20 Hz, OFFBOARD, stop the stream for 2.5 s, stream
again for 5 s, stop for good. Prints every HEARTBEAT (mode, armed, system_status) and every change of
CURRENT_MODE (mode, intended mode).

    PX4_SITL=/path/to/px4-sitl python scripts/px4_offboard_resume.py [--instance 5]

Measured on PX4-Autopilot main of 2025-02 (SIH, airframe 10040): the failsafe flies Hold, intending
OFFBOARD (CURRENT_MODE custom_mode 50593792, intended_custom_mode 393216; HEARTBEAT system_status 5,
MAV_STATE_CRITICAL), and the first setpoints of the resumed stream end it: OFFBOARD again within
0.1 s, system_status 4 (sim_autopilot/px4_model.py emulates it; docs/px4_sitl.md).
"""

from __future__ import annotations

import argparse
import os
import re
import struct
import subprocess
import time

from pymavlink import mavutil

HOLD, OFFBOARD = 50593792, 393216
SETPOINT_PERIOD_S = 0.05


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--instance", type=int, default=5)
    args = ap.parse_args()
    if not args.px4_sitl:
        ap.error("no PX4 SITL: --px4-sitl or PX4_SITL")
    started = subprocess.run(
        [args.px4_sitl, "start", "--instance", str(args.instance)], capture_output=True, text=True, check=True
    )
    line = started.stdout.strip().splitlines()[-1]
    pid = re.search(r"pid=(\d+)", line).group(1)
    try:
        fly(re.search(r"url=udpin://(\S+)", line).group(1), int(re.search(r"sysid=(\d+)", line).group(1)))
    finally:
        subprocess.run([args.px4_sitl, "stop", pid], check=False)


def fly(address: str, sysid: int) -> None:
    m = mavutil.mavlink_connection(f"udpin:{address}", source_system=245)
    m.wait_heartbeat(timeout=30)
    t0 = time.monotonic()
    last_mode: tuple[int, int] | None = None

    def command(cmd: int, *params: float) -> None:
        m.mav.command_long_send(sysid, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))

    def watch(seconds: float, stream: bool) -> None:
        nonlocal last_mode
        end, due = time.monotonic() + seconds, time.monotonic()
        while time.monotonic() < end:
            if stream and time.monotonic() >= due:
                m.mav.set_position_target_local_ned_send(
                    0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, *[0.0] * 11
                )
                due += SETPOINT_PERIOD_S
            msg = m.recv_match(type=["HEARTBEAT", "CURRENT_MODE", "STATUSTEXT"], blocking=True, timeout=0.01)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            t = time.monotonic() - t0
            if msg.get_type() == "HEARTBEAT":
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                status = msg.system_status
                print(f"{t:6.2f} HEARTBEAT mode {msg.custom_mode} armed {armed} system_status {status}")
            elif msg.get_type() == "CURRENT_MODE":
                mode = (msg.custom_mode, msg.intended_custom_mode)
                if mode != last_mode:
                    print(f"{t:6.2f} CURRENT_MODE custom_mode {mode[0]} intended {mode[1]}")
                    last_mode = mode
            else:
                print(f"{t:6.2f} STATUSTEXT {msg.text.strip()}")

    m.mav.param_set_send(sysid, 1, b"COM_OBL_RC_ACT", struct.unpack("f", struct.pack("i", 5))[0],
                         mavutil.mavlink.MAV_PARAM_TYPE_INT32)  # fmt: skip
    m.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", 3.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 436, 50_000)  # CURRENT_MODE
    watch(2.0, False)
    for _ in range(30):
        command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        if hb and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            break
    command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, *[float("nan")] * 4)
    print("-- takeoff")
    watch(12.0, False)
    print("-- streaming, then OFFBOARD")
    watch(1.0, True)
    command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)  # custom, main mode 6: OFFBOARD
    watch(3.0, True)
    print("-- stream stopped")
    watch(2.5, False)
    print("-- stream resumed")
    watch(5.0, True)
    print("-- stream stopped for good")
    watch(2.0, False)


if __name__ == "__main__":
    main()
