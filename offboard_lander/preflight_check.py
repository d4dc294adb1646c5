"""The preflight against a vehicle: read the parameters preflight.py judges, optionally set the
values it recommends (and read them back: PX4 may clamp), say what it found, and refuse what
would end badly (PreflightError) before anything arms."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Protocol

from .errors import LinkError, PreflightError
from .mission.schema import Mission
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
    return findings
