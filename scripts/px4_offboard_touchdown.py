"""What real PX4's land detector does under an OFFBOARD velocity descent onto the ground: flies PX4
SITL (SIH) with pymavlink alone: arm, take off to 3 m, OFFBOARD, descend at 0.6 m/s to 1 m, then at
each asked speed to the ground and on, streaming the same setpoint (20 Hz) and asking for a normal
disarm every 0.25 s. Records the truth (HIL_STATE_QUATERNION), the thrust setpoint (ATTITUDE_TARGET)
and EXTENDED_SYS_STATE, and prints, from the true touchdown: when the thrust falls to MPC_THR_MIN
(PX4's ground_contact: mc_pos_control cuts to it, src/modules/mc_pos_control/
MulticopterPositionControl.cpp, flying_but_ground_contact), when it falls to zero (landed), when
EXTENDED_SYS_STATE says ON_GROUND, and when a disarm was first accepted (PX4 takes one once
maybe_landed: src/modules/commander/Commander.cpp, disarm).

    PX4_SITL=/path/to/px4-sitl python scripts/px4_offboard_touchdown.py [--instance 6] [--speeds 0.3,0.5]

sim_autopilot/land_detector.py is fitted to what this printed (docs/px4_sitl.md).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import time

from pymavlink import mavutil

SETPOINT_PERIOD_S = 0.05
VELOCITY_ONLY = 0b110111000111  # SET_POSITION_TARGET_LOCAL_NED type_mask: vx, vy, vz
MSG_INTERVALS_US = {115: 20_000, 83: 20_000, 245: 20_000}  # HIL_STATE_QUATERNION, ATTITUDE_TARGET, ESS
ON_GROUND = 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4-sitl", default=os.environ.get("PX4_SITL"), help="the px4-sitl script")
    ap.add_argument("--instance", type=int, default=6)
    ap.add_argument("--speeds", default="0.3,0.5", help="descent speeds onto the ground, m/s")
    ap.add_argument("--auto-land", action="store_true", help="AUTO.LAND from 1 m instead (NAV_LAND)")
    ap.add_argument("--trace", action="store_true", help="also print the height and thrust around it")
    args = ap.parse_args()
    if not args.px4_sitl:
        ap.error("no PX4 SITL: --px4-sitl or PX4_SITL")
    for speed in (float(s) for s in args.speeds.split(",")):
        started = subprocess.run(
            [args.px4_sitl, "start", "--instance", str(args.instance)],
            capture_output=True,
            text=True,
            check=True,
        )
        line = started.stdout.strip().splitlines()[-1]
        pid = re.search(r"pid=(\d+)", line).group(1)
        try:
            address = re.search(r"url=udpin://(\S+)", line).group(1)
            fly(address, int(re.search(r"sysid=(\d+)", line).group(1)), speed, args.trace, args.auto_land)
        finally:
            subprocess.run([args.px4_sitl, "stop", pid], check=False)


def fly(address: str, sysid: int, speed_m_s: float, trace: bool, auto_land: bool = False) -> None:
    m = mavutil.mavlink_connection(f"udpin:{address}", source_system=245)
    m.wait_heartbeat(timeout=30)
    t0 = time.monotonic()
    log: list[tuple[float, str, object]] = []
    armed = [False]

    def command(cmd: int, *params: float) -> None:
        m.mav.command_long_send(sysid, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))

    def watch(seconds: float, vz: float | None, disarm_every_s: float | None = None, until=None) -> None:
        end, due, ask = time.monotonic() + seconds, time.monotonic(), time.monotonic()
        while time.monotonic() < end and (until is None or not until()):
            now = time.monotonic()
            if vz is not None and now >= due:
                m.mav.set_position_target_local_ned_send(
                    0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY,
                    0, 0, 0, 0.0, 0.0, vz, 0, 0, 0, 0, 0,
                )  # fmt: skip
                due += SETPOINT_PERIOD_S
            if disarm_every_s is not None and now >= ask and armed[0]:
                command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
                log.append((now - t0, "disarm?", None))
                ask += disarm_every_s
            msg = m.recv_match(blocking=True, timeout=0.005)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            t, kind = time.monotonic() - t0, msg.get_type()
            if kind == "HIL_STATE_QUATERNION":
                log.append((t, "alt", msg.alt / 1000.0))
            elif kind == "ATTITUDE_TARGET":
                log.append((t, "thrust", msg.thrust))
            elif kind == "EXTENDED_SYS_STATE":
                log.append((t, "landed_state", msg.landed_state))
            elif kind == "HEARTBEAT":
                armed[0] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                log.append((t, "armed", armed[0]))
            elif kind == "COMMAND_ACK" and msg.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                log.append((t, "disarm_ack", msg.result))
            elif kind == "STATUSTEXT":
                log.append((t, "text", msg.text.strip()))

    m.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", 3.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    for msg_id, us in MSG_INTERVALS_US.items():
        command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
    watch(2.0, None)
    for _ in range(30):
        command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        watch(1.0, None, until=lambda: armed[0])
        if armed[0]:
            break
    command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, *[float("nan")] * 4)
    watch(12.0, None)
    watch(1.0, 0.0)
    command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)  # custom, main mode 6: OFFBOARD
    watch(1.0, 0.0)
    ground = next(a for _, k, a in log if k == "alt")  # where it stood before the takeoff
    watch(20.0, 0.6, until=lambda: _last(log, "alt") < ground + 1.0)
    log.append((time.monotonic() - t0, "slow", speed_m_s))
    if auto_land:
        command(mavutil.mavlink.MAV_CMD_NAV_LAND, *[float("nan")] * 7)
    watch(25.0, None if auto_land else speed_m_s, disarm_every_s=0.25, until=lambda: not armed[0])
    watch(1.0, None)
    report(log, speed_m_s, trace)


def _last(log, kind):
    return next(v for _, k, v in reversed(log) if k == kind)


def report(log, speed_m_s: float, trace: bool, auto_land: bool = False) -> None:
    slow_s = next(t for t, k, _ in log if k == "slow")
    alts = [(t, a) for t, k, a in log if k == "alt" and t > slow_s]
    rest = alts[-1][1]
    touchdown_s = next(t for t, a in alts if a < rest + 0.003)  # within 3 mm of where it came to rest
    after = [(t, k, v) for t, k, v in log if t >= touchdown_s]
    thrusts = [(t, v) for t, k, v in after if k == "thrust"]
    thr_min = min(v for _, v in thrusts if v > 0.01) if any(v > 0.01 for _, v in thrusts) else None

    def first(pred):
        return next((t - touchdown_s for t, k, v in after if pred(k, v)), None)

    at_min = first(lambda k, v: k == "thrust" and thr_min is not None and abs(v - thr_min) < 1e-3)
    at_zero = first(lambda k, v: k == "thrust" and v < 0.01)
    on_ground = first(lambda k, v: k == "landed_state" and v == ON_GROUND)
    accepted = first(lambda k, v: k == "disarm_ack" and v == 0)
    if trace:
        alt = 0.0
        for t, k, v in log:
            if k == "alt":
                alt = v - rest
            elif k == "thrust" and -0.5 < t - touchdown_s < 4.0:
                print(f"  {t - touchdown_s:+6.2f} s  height {alt:+.3f} m  thrust {v:.3f}")
    texts = [(round(t - touchdown_s, 2), v) for t, k, v in after if k == "text"]
    print(
        f"vz {speed_m_s:.2f} m/s: from the true touchdown, thrust at its minimum {thr_min} +{at_min} s, "
        f"zero +{at_zero} s, ON_GROUND +{on_ground} s, disarm accepted +{accepted} s; texts {texts}"
    )


if __name__ == "__main__":
    main()
