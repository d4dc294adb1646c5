"""The preflight against a vehicle: read the parameters preflight.py judges, optionally set the
values it recommends (and read them back: PX4 may clamp), say what it found, and refuse what
would end badly (PreflightError) before anything arms."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

from .errors import LinkError, PreflightError
from .mission.schema import PRECLAND_INTEGER, Mission
from .preflight import INTEGER, PARAMS, Finding, Needs, assess, blocking, describe, settable

log = logging.getLogger(__name__)


class ParamAccess(Protocol):
    name: str

    async def get_param(self, name: str, integer: bool) -> float | None: ...

    async def set_param(self, name: str, value: float, integer: bool) -> None: ...


async def check_params(
    uav: ParamAccess, mission: Mission, set_params: bool, echo: Callable[[str], None] = log.info
) -> list[Finding]:
    needs = Needs.of(mission)
    values = {name: await uav.get_param(name, integer) for name, integer in PARAMS}
    if all(v is None for v in values.values()):
        raise LinkError(f"{uav.name}: no parameter read was answered (a link that drops PARAM_* messages?)")
    findings = assess(values, needs)
    if set_params:
        todo = settable(findings)
        for name, value in todo.items():
            await uav.set_param(name, value, name in INTEGER)
            echo(f"preflight: {uav.name}: set {name} to {value:g} (was {values[name]:g}; PX4 keeps it)")
        for name in todo:
            values[name] = await uav.get_param(name, name in INTEGER)
            if values[name] is None:
                raise LinkError(f"{uav.name}: {name} set, but it does not read back")
        findings = assess(values, needs)
    for f in findings:
        echo(f"preflight: {uav.name}: {describe(f)}")
    if not findings:
        echo(f"preflight: {uav.name}: PX4's parameters suit this mission")
    stop = blocking(findings)
    if stop:
        names = ", ".join(f.name for f in stop)
        fix = "" if set_params else "; `--set-params` sets the recommended values"
        raise PreflightError(f"{uav.name}: {names} would make this mission end badly: nothing armed{fix}")
    await check_precland_params(uav, mission, set_params, echo)
    return findings


# the angular form is encoded for PX4's estimator with its sensor as these say (vehicle/landing_target.py);
# LTEST_SENS_POS_X/Y: the camera's mount offset (uav.camera.mount_offset_m), within SENS_POS_TOL_M: it
# biases the target by as much (LTEST_SENS_POS_Z scales the height only, by a few per cent)
ANGULAR_GEOMETRY = {"LTEST_SENS_ROT": 2.0, "LTEST_SCALE_X": 1.0, "LTEST_SCALE_Y": 1.0}
SENS_POS_TOL_M = 0.05


async def check_precland_params(
    uav: ParamAccess, mission: Mission, set_params: bool, echo: Callable[[str], None]
) -> None:
    """For ``landing.strategy: px4_precland``: the mission's ``px4_params`` (PX4's PLD_*, LTEST_*)
    as PX4 has them, or set and read back with ``set_params``; for the angular form, PX4's estimator
    with the sensor geometry the app encodes for, and not in its static mode over a moving deck
    (LTEST_MODE 1: EKF2 would take the target's relative velocity for the vehicle's own).
    PreflightError, nothing armed, for any that is not so."""
    landing = mission.landing
    if landing.strategy != "px4_precland":
        return
    wrong = []
    for name, value in landing.px4_params.items():
        integer = name in PRECLAND_INTEGER
        has = await uav.get_param(name, integer)
        if has is None:
            raise PreflightError(f"{uav.name}: PX4 has no {name} (landing.px4_params): nothing armed")
        if math.isclose(has, value, rel_tol=1e-6, abs_tol=1e-9):
            continue
        if not set_params:
            wrong.append(f"{name} is {has:g}, the mission asks {value:g}")
            continue
        await uav.set_param(name, value, integer)
        got = await uav.get_param(name, integer)
        if got is None or not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
            wrong.append(f"{name} set to {value:g}, PX4 keeps {got}")
            continue
        echo(f"preflight: {uav.name}: set {name} to {value:g} (was {has:g}; landing.px4_params)")
    if landing.target_form == "angular":
        mount = dict(
            zip(("LTEST_SENS_POS_X", "LTEST_SENS_POS_Y"), mission.uav.camera.mount_offset_m[:2], strict=True)
        )
        for name, want in {**ANGULAR_GEOMETRY, **mount}.items():
            has = await uav.get_param(name, name in PRECLAND_INTEGER)
            if has is None:
                wrong.append(f"no {name}: PX4 has no landing_target_estimator for the angular form")
                break
            if not math.isclose(has, want, abs_tol=SENS_POS_TOL_M if name in mount else 1e-6):
                wrong.append(f"{name} is {has:g}: the angular form is sent for {want:g}")
        mode = await uav.get_param("LTEST_MODE", True)
        if mode == 1 and Needs.of(mission).deck_speed_m_s:
            wrong.append("LTEST_MODE is 1 (a static target) over a moving deck")
    if wrong:
        fix = "" if set_params else " (`--set-params` sets the mission's px4_params)"
        raise PreflightError(f"{uav.name}: PX4's precision landing: {'; '.join(wrong)}: nothing armed{fix}")
