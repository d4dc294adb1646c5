"""A MAVSDK 4 client flies against `offboard-lander sim` exactly as against PX4 SITL (real time)."""

import asyncio
import math

import pytest
from mavsdk_flight import DemoPlan, demo_flight

from offboard_lander.clock import LoopClock
from offboard_lander.sim_process import SimProcess, free_udp_port
from offboard_lander.vehicle.mavsdk_vehicle import connect_vehicles

pytestmark = [pytest.mark.realtime, pytest.mark.slots(1)]  # no camera (tests/machine_share.py)


async def test_mavsdk_discovers_both_systems_flies_offboard_legs_lands_and_disarms():
    plan = DemoPlan()
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        result = await asyncio.wait_for(demo_flight(sim.uav_url, sim.ugv_url, plan), timeout=150)
        await sim.stop()
    report = sim.report

    # what MAVSDK saw
    assert result.modes_seen == ["OFFBOARD"]
    assert result.mode_after_offboard_stop == "HOLD"
    assert result.landed_state_after_land == "ON_GROUND" and result.disarmed_after_land
    for leg in result.legs:  # 2 m/s for 4 s, then 3 s at zero: 8 m, as PX4's velocity loop flies it
        assert leg.flown_m == pytest.approx(leg.commanded_m, rel=0.15), leg
        assert abs(leg.cross_m) < 1.0, leg
    assert result.max_relative_altitude_m == pytest.approx(plan.altitude_m, abs=0.8)

    # what really happened (the simulator's ground truth)
    uav = report["uav"]
    assert uav["final_armed"] is False
    assert uav["trajectory"]["max_height_m"] == pytest.approx(plan.altitude_m + 0.39, abs=1.0)
    assert len(uav["touchdowns"]) == 1 and uav["touchdowns"][0]["rel_speed_m_s"] < 0.8  # x500: no crawl
    end = uav["touchdowns"][0]["uav_ned_m"]
    assert math.hypot(end[0] - 8.0, end[1] - 8.0) < 2.0  # landed where the two legs ended
    # the UGV moved as scripted (0.4 m/s from 3 s after liftoff), and MAVSDK saw it move
    driven = report["ugv"]["distance_driven_m"]
    expected = 0.4 * (report["sim_time_s"] - uav["liftoffs_s"][0] - 3.0) - 0.08  # less the 0.4 s ramp
    assert driven == pytest.approx(expected, abs=0.3)
    assert result.ugv_moved_m == pytest.approx(driven - 0.4 * 1.5, abs=3.0)  # GPS noise ~1 m
    assert report["realtime"]["overruns"] == 0


async def test_offboard_starts_although_a_heartbeat_dropped_the_setpoint_set_before_it(caplog):
    """MAVSDK forgets a setpoint set before ``start()`` when a heartbeat without OFFBOARD comes in
    between (its 3 s grace period runs from the last ``start()``); CI once lost a flight to that race.
    Also: the link learns the local frame's origin from GPS_GLOBAL_ORIGIN (no stand-in)."""
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        clock = LoopClock()
        async with connect_vehicles({"ugv": (sim.ugv_url, 2)}, clock) as vehicles:
            ugv = vehicles["ugv"]
            st = ugv.state()
            assert st.origin == st.home  # before any arming, PX4's home is at the origin
            assert "GPS_GLOBAL_ORIGIN" not in caplog.text  # it answered: no stand-in
            await ugv.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
            await asyncio.sleep(4.5)  # past the grace period; heartbeats come at 1 Hz
            await ugv.start_offboard()
            assert ugv.state().flight_mode == "OFFBOARD"
            await ugv.hold()
        await sim.stop()
    assert sim.report["ugv"]["final_mode"] == "AUTO.LOITER"  # PX4 names Hold so
