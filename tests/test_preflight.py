"""The preflight: PX4's parameters judged against the mission (offboard_lander/preflight.py), and
`fly` / `offboard-lander preflight` refusing to arm on one that would end the mission badly, on the
simulator and on real PX4 SITL."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import pytest
import yaml
from px4_sitl import px4_sitl

from offboard_lander.cli import EXIT_PREFLIGHT
from offboard_lander.mission.schema import load_mission
from offboard_lander.preflight import PARAMS, Needs, assess, blocking, settable
from offboard_lander.sim_process import SimProcess, free_udp_port

ROOT = Path(__file__).parents[1]
LAND = ROOT / "missions" / "land.yaml"
TAKEOFF_LAND = ROOT / "missions" / "takeoff_land.yaml"
# real PX4 SITL's values (PARAM_VALUE, PX4 main of 2025-02)
PX4_DEFAULTS = {
    "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_RC_IN_MODE": 1, "COM_RCL_EXCEPT": 0, "NAV_RCL_ACT": 2,
    "NAV_DLL_ACT": 0, "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_DN": 1.5, "MPC_LAND_SPEED": 0.7,
    "LNDMC_XY_VEL_MAX": 1.5, "LNDMC_Z_VEL_MAX": 0.25, "COM_DISARM_LAND": 2.0, "COM_LOW_BAT_ACT": 3,
}  # fmt: skip


def _mission(path: Path = LAND, **ugv):
    m = load_mission(path)
    return m.model_copy(update={"ugv": m.ugv.model_copy(update=ugv)})


def _names(findings) -> set[str]:
    return {f.name for f in findings}


def test_px4s_defaults_block_only_the_offboard_loss_fallback_over_a_moving_deck():
    findings = assess(PX4_DEFAULTS, Needs.of(_mission()))
    # an offboard loss with no pilot descends where it is: over a moving deck, onto it or beside it
    # (the fault matrix's link_loss_both row, 3 of 20 unsafe at 1 m/s): blocks, Hold recommended
    assert [(f.name, f.recommended) for f in blocking(findings)] == [("COM_OBL_RC_ACT", 5)]
    # said: the land detector's 1.5 m/s is within 1 m/s of a 1 m/s deck (2 recommended); an RC
    # loss in Offboard flies Return
    assert _names(findings) == {"COM_OBL_RC_ACT", "LNDMC_XY_VEL_MAX", "COM_RCL_EXCEPT"}
    assert settable(findings) == {"COM_OBL_RC_ACT": 5, "LNDMC_XY_VEL_MAX": 2.0}
    fixed = {**PX4_DEFAULTS, **settable(findings)}
    assert blocking(assess(fixed, Needs.of(_mission()))) == []
    for still in (0.0, None):  # a deck that stands still, or no landing on a deck: said, not blocked
        needs = Needs.of(_mission(max_speed_m_s=0.0) if still == 0.0 else _mission(TAKEOFF_LAND))
        (f,) = [f for f in assess(PX4_DEFAULTS, needs) if f.name == "COM_OBL_RC_ACT"]
        assert not f.blocking and f.recommended == 5


def test_a_deck_faster_than_the_land_detector_blocks_and_the_fix_is_above_it():
    needs = Needs.of(_mission(max_speed_m_s=3.0))
    assert needs.deck_speed_m_s == 3.0
    (f,) = [f for f in blocking(assess(PX4_DEFAULTS, needs)) if f.name != "COM_OBL_RC_ACT"]
    assert f.name == "LNDMC_XY_VEL_MAX" and f.recommended == 4.0
    fixed = {**PX4_DEFAULTS, **settable(assess(PX4_DEFAULTS, needs))}
    assert blocking(assess(fixed, needs)) == []
    # a mission that lands on no UGV does not care about the deck
    assert "LNDMC_XY_VEL_MAX" not in _names(
        assess(PX4_DEFAULTS, Needs.of(_mission(TAKEOFF_LAND, max_speed_m_s=3)))
    )


def test_a_speed_cap_under_the_deck_blocks_one_under_the_mission_only_warns():
    needs = Needs.of(_mission(max_speed_m_s=3.0))
    slow = {**PX4_DEFAULTS, "LNDMC_XY_VEL_MAX": 4.0, "MPC_XY_VEL_MAX": 2.0}
    (f,) = [f for f in assess(slow, needs) if f.name == "MPC_XY_VEL_MAX"]
    assert f.blocking and f.recommended >= needs.max_xy_speed_m_s
    capped = {**slow, "MPC_XY_VEL_MAX": 6.0}  # under the landing's 8 m/s search speed, above the deck
    (f,) = [f for f in assess(capped, needs) if f.name == "MPC_XY_VEL_MAX"]
    assert not f.blocking and f.recommended == 9.0  # 8 m/s, and 0.6 of EKF velocity bias corrected


def test_dangerous_failsafe_actions_and_detector_settings_are_named_with_their_fix():
    needs = Needs.of(_mission())
    bad = {
        **PX4_DEFAULTS, "COM_OBL_RC_ACT": 7, "COM_OF_LOSS_T": 5.0, "COM_DISARM_LAND": -1.0,
        "LNDMC_Z_VEL_MAX": 0.7, "MPC_Z_VEL_MAX_DN": 0.5, "COM_LOW_BAT_ACT": 2,
    }  # fmt: skip
    findings = {f.name: f for f in assess(bad, needs)}
    assert findings["COM_OBL_RC_ACT"].recommended == 5 and "falls" in findings["COM_OBL_RC_ACT"].says
    assert findings["COM_OF_LOSS_T"].recommended == 1.0
    assert findings["COM_DISARM_LAND"].recommended == 2.0
    assert findings["COM_LOW_BAT_ACT"].recommended == 3 and "lands there" in findings["COM_LOW_BAT_ACT"].says
    # AUTO.LAND's 0.7 m/s is under 1.1 x 0.7 (the landing's press on the deck, 1 m/s, is not): PX4
    # would lower it itself (to the slower / 1.2), so said and set, not blocking
    assert needs.touchdown_m_s == 1.0
    assert not findings["LNDMC_Z_VEL_MAX"].blocking
    assert findings["LNDMC_Z_VEL_MAX"].recommended * 1.1 <= 0.7
    assert findings["MPC_Z_VEL_MAX_DN"].recommended == needs.max_descent_m_s
    fixed = {**bad, **settable(list(findings.values()))}
    assert _names(assess(fixed, needs)) == {"COM_RCL_EXCEPT"}  # said, never changed


def test_a_parameter_that_does_not_answer_is_never_set_and_blocks_a_landing_it_guards():
    values = {**PX4_DEFAULTS, "LNDMC_XY_VEL_MAX": None, "NAV_DLL_ACT": None}
    findings = {f.name: f for f in assess(values, Needs.of(_mission()))}
    assert findings["LNDMC_XY_VEL_MAX"].blocking  # a landing on the deck cannot be checked
    assert not findings["NAV_DLL_ACT"].blocking  # said: not checked
    assert "LNDMC_XY_VEL_MAX" not in settable(list(findings.values()))
    no_landing = assess(values, Needs.of(_mission(TAKEOFF_LAND)))
    assert blocking(no_landing) == []
    assert len(PARAMS) == len(PX4_DEFAULTS)


async def _cli(*args: str, timeout_s: float = 90.0) -> tuple[int, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "offboard_lander", *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    out, _ = await asyncio.wait_for(proc.communicate(), timeout_s)
    assert "Traceback" not in out.decode(), out.decode()
    return proc.returncode, out.decode()


def _fast_mission(tmp_path: Path, connection: str, system_id: int = 1) -> Path:
    data = yaml.safe_load(LAND.read_text())
    data["uav"]["connection"], data["uav"]["system_id"] = connection, system_id
    data["ugv"]["max_speed_m_s"] = 3.0
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.realtime
@pytest.mark.slots(1)  # a frame or two of the camera, no flight
async def test_fly_does_not_arm_on_a_blocking_parameter_and_set_params_fixes_it(tmp_path):
    async with SimProcess(free_udp_port(), free_udp_port()) as sim:
        mission = _fast_mission(tmp_path, sim.uav_url)
        rc, out = await _cli(
            "fly", "--mission", str(mission), "--ugv", sim.ugv_url, "--camera", sim.camera_url,
            "--command-port", "0",
        )  # fmt: skip
        assert rc == EXIT_PREFLIGHT and "LNDMC_XY_VEL_MAX = 1.5" in out and "--set-params" in out, out
        rc, out = await _cli("preflight", "--mission", str(mission), "--set-params")
        assert rc == 0 and "set LNDMC_XY_VEL_MAX to 4 (was 1.5" in out, out
        rc, out = await _cli("preflight", "--mission", str(mission))
        assert rc == 0 and "LNDMC_XY_VEL_MAX" not in out, out
        await sim.stop()
    counters = sim.report["links"]["uav"]["counters"]
    assert "command MAV_CMD_COMPONENT_ARM_DISARM" not in counters and sim.report["uav"]["liftoffs_s"] == []


@pytest.mark.realtime
@pytest.mark.slots(1)  # no camera
async def test_preflight_reads_and_sets_real_px4_parameters(tmp_path):
    async with px4_sitl(first_instance=3) as px4:
        url = f"udpin://0.0.0.0:{px4.url.rsplit(':', 1)[1]}"
        rc, out = await _cli(
            "preflight", "--mission", str(LAND), "--connection", url, "--system-id", str(px4.sysid)
        )
        # every one read; over land.yaml's moving deck PX4's default offboard-loss fallback blocks
        assert rc == EXIT_PREFLIGHT and "COM_RCL_EXCEPT = 0" in out and "absent" not in out, out
        assert "BLOCKS COM_OBL_RC_ACT = 0" in out, out
        mission = _fast_mission(tmp_path, url, px4.sysid)
        rc, out = await _cli("preflight", "--mission", str(mission))
        assert rc == EXIT_PREFLIGHT and "BLOCKS LNDMC_XY_VEL_MAX = 1.5" in out, out
        rc, out = await _cli("preflight", "--mission", str(mission), "--set-params")
        assert rc == 0 and "set LNDMC_XY_VEL_MAX to 4 (was 1.5" in out, out
        rc, out = await _cli("preflight", "--mission", str(mission))
        assert rc == 0 and "LNDMC_XY_VEL_MAX" not in out, out  # PX4 kept it


def test_over_a_moving_deck_the_offboard_loss_must_be_known_and_short():
    moving, still = Needs.of(_mission()), Needs.of(_mission(max_speed_m_s=0.0))
    for unread in ("COM_OBL_RC_ACT", "COM_OF_LOSS_T"):  # a lost read over a lossy link: not armed on it
        values = {**PX4_DEFAULTS, "COM_OBL_RC_ACT": 5, unread: None}
        assert [f.name for f in blocking(assess(values, moving))] == [unread]
        assert blocking(assess(values, still)) == []
    hold = {**PX4_DEFAULTS, "COM_OBL_RC_ACT": 5}
    long_loss = {**hold, "COM_OF_LOSS_T": 3.0}  # 3 s on the descent's last setpoint: onto the deck
    (f,) = blocking(assess(long_loss, moving))
    assert f.name == "COM_OF_LOSS_T" and f.recommended == moving.setpoint_loss_s == 1.0
    assert blocking(assess(long_loss, still)) == []
    for act, blocks_moving, blocks_still in ((3, False, False), (5, False, False), (4, True, False),
                                             (7, True, True), (9, True, False)):  # fmt: skip
        values = {**PX4_DEFAULTS, "COM_OBL_RC_ACT": act}
        assert bool(blocking(assess(values, moving))) is blocks_moving, act
        assert bool(blocking(assess(values, still))) is blocks_still, act
    no_offboard = Needs(0.0, 0.0, None, offboard=False)  # takeoff, hold, land: never in OFFBOARD
    assert blocking(assess({**PX4_DEFAULTS, "COM_OBL_RC_ACT": 7}, no_offboard)) == []
