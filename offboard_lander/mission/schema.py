"""The mission file (YAML, version 1), parsed once into typed values; a bad file names the field.

    version: 1
    uav: {connection: udpin://0.0.0.0:14540, system_id: 1, camera: http://127.0.0.1:8090/camera.mjpg}
    ugv: {connection: udpin://0.0.0.0:14541, system_id: 2, deck_height_m: 0.39}
    landing: {preset: default, overrides: {descent_speed_m_s: 0.5}}
    actions:
      - {action: takeoff, altitude_m: 7.0, expected_s: 25}
      - {action: goto, north_m: -10.0, east_m: 20.0, altitude_m: 7.0, expected_s: 25}
      - {action: land_on_ugv, expected_s: 90}

An action's ``expected_s`` is the paper's "estimated time": with a margin it is its timeout.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import LanderError
from ..landing.params import PRESETS, LandingParams, preset

Pos = Annotated[float, Field(gt=0)]
TIMEOUT_MARGIN = 1.5
TIMEOUT_EXTRA_S = 10.0


class MissionError(LanderError):
    """A mission file that cannot be flown: names the file, the field and what was expected."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class UavLink(_Strict):
    connection: str = "udpin://0.0.0.0:14540"
    system_id: Annotated[int, Field(ge=1, le=255)] = 1
    camera: str = "http://127.0.0.1:8090/camera.mjpg"
    camera_latency_s: Annotated[float, Field(ge=0)] = 0.03  # for cameras that stamp nothing


class UgvLink(_Strict):
    connection: str = "udpin://0.0.0.0:14541"
    system_id: Annotated[int, Field(ge=1, le=255)] = 2
    deck_height_m: Pos = 0.39


class Landing(_Strict):
    preset: str = "default"
    overrides: dict = {}

    @model_validator(mode="after")
    def _known(self) -> Landing:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; known: {', '.join(PRESETS)}")
        unknown = set(self.overrides) - set(LandingParams.model_fields)
        if unknown:
            raise ValueError(f"unknown landing parameter(s): {', '.join(sorted(unknown))}")
        return self

    def params(self) -> LandingParams:
        return preset(self.preset, **self.overrides)


class _Action(_Strict):
    expected_s: Pos

    @property
    def timeout_s(self) -> float:
        return self.expected_s * TIMEOUT_MARGIN + TIMEOUT_EXTRA_S


class Takeoff(_Action):
    action: Literal["takeoff"]
    altitude_m: Annotated[float, Field(gt=0.5, le=100)] = 7.0


class Goto(_Action):
    action: Literal["goto"]
    north_m: float
    east_m: float
    altitude_m: Annotated[float, Field(gt=0.5, le=100)]
    speed_m_s: Annotated[float, Field(gt=0, le=12)] = 3.0


class LandOnUgv(_Action):
    action: Literal["land_on_ugv"]


Action = Annotated[Takeoff | Goto | LandOnUgv, Field(discriminator="action")]


class Mission(_Strict):
    version: Literal[1]
    name: str = "mission"
    uav: UavLink = UavLink()
    ugv: UgvLink = UgvLink()
    landing: Landing = Landing()
    actions: Annotated[list[Action], Field(min_length=1)]

    @model_validator(mode="after")
    def _lands_last(self) -> Mission:
        kinds = [a.action for a in self.actions]
        if kinds.count("land_on_ugv") > 1 or ("land_on_ugv" in kinds and kinds[-1] != "land_on_ugv"):
            raise ValueError("land_on_ugv can only be the last action")
        if kinds[0] != "takeoff" and any(k in ("goto", "land_on_ugv") for k in kinds):
            raise ValueError("the first action must be takeoff before goto or land_on_ugv")
        return self


def _explain(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid mission file"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        got = e.get("input")
        shown = "" if isinstance(got, dict | list) or got is None else f" (got {got!r})"
        lines.append(f"  {loc}: {e['msg'].removeprefix('Value error, ')}{shown}")
    return "\n".join(lines)


def load_mission(path: str | Path) -> Mission:
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise MissionError(f"{p}: cannot read the mission file: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise MissionError(f"{p}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise MissionError(f"{p}: a mission file is a YAML mapping")
    try:
        return Mission.model_validate(data)
    except ValidationError as err:
        raise MissionError(_explain(str(p), err)) from None
