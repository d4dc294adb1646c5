"""The mission file (YAML, version 1), parsed once into typed values; a bad file names the field.

    version: 1
    name: land
    uav:
      connection: udpin://0.0.0.0:14540
      system_id: 1
      camera: {url: http://127.0.0.1:8090/camera.mjpg, latency_s: 0.03}
      emergency: hold_then_land          # or: return
      actions:
        - {action: takeoff, altitude_m: 7.0, expected_s: 25}
        - {action: goto, north_m: -10.0, east_m: 20.0, altitude_m: 7.0, expected_s: 25}
        - {action: land_on_ugv, expected_s: 90}
    ugv:
      connection: udpin://0.0.0.0:14541
      system_id: 2
      deck_height_m: 0.39
      max_speed_m_s: 1.0                 # the deck's top speed while landing (for the preflight)
      actions: []                        # e.g. {action: ugv_drive, speed_m_s: 0.5, ...}
    marker: {dictionary: DICT_4X4_50, id: 16, size_m: 0.4, nested: {id: 3, size_m: 0.06}}
    landing: {preset: default, overrides: {descent_speed_m_s: 0.5}}

Each robot runs its own actions in order, both robots at once. An action's ``expected_s`` is the
paper's "estimated time": with a margin it is its timeout.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import LanderError
from ..landing.params import PRESETS, LandingParams, preset

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
Altitude = Annotated[float, Field(gt=0.5, le=100)]
TIMEOUT_MARGIN = 1.5
TIMEOUT_EXTRA_S = 10.0
ROBOTS = ("uav", "ugv")


class MissionError(LanderError):
    """A mission file that cannot be flown: names the file, the field and what was expected."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # no NaN or inf anywhere


# -- actions ---------------------------------------------------------------------------------------
class _Action(_Strict):
    expected_s: Pos

    @property
    def timeout_s(self) -> float:
        return self.expected_s * TIMEOUT_MARGIN + TIMEOUT_EXTRA_S


class Takeoff(_Action):
    action: Literal["takeoff"]
    altitude_m: Altitude = 7.0


class Goto(_Action):
    """To a local NED point (north_m, east_m) or a global one (lat_deg, lon_deg); altitude above home."""

    action: Literal["goto"]
    north_m: float | None = None
    east_m: float | None = None
    lat_deg: Annotated[float, Field(ge=-90, le=90)] | None = None
    lon_deg: Annotated[float, Field(ge=-180, le=180)] | None = None
    altitude_m: Altitude
    speed_m_s: Annotated[float, Field(gt=0, le=12)] = 3.0

    @model_validator(mode="after")
    def _one_kind_of_point(self) -> Goto:
        given = [v is not None for v in (self.north_m, self.east_m, self.lat_deg, self.lon_deg)]
        if given not in ([True, True, False, False], [False, False, True, True]):
            raise ValueError("give either north_m and east_m, or lat_deg and lon_deg")
        return self


class Hold(_Action):
    action: Literal["hold"]
    duration_s: Pos


class VelocityStep(_Strict):
    """One offboard velocity setpoint (local NED, up positive), held for ``duration_s``."""

    north_m_s: Annotated[float, Field(ge=-12, le=12)] = 0.0
    east_m_s: Annotated[float, Field(ge=-12, le=12)] = 0.0
    up_m_s: Annotated[float, Field(ge=-3, le=3)] = 0.0
    duration_s: Annotated[float, Field(ge=0.01, le=600)]


class Velocity(_Action):
    """Offboard velocity setpoints at 100 Hz, one step after the other, then Hold; the height above
    home kept between ``min_altitude_m`` and ``max_altitude_m`` (a step's climb or descent stops
    there, its horizontal velocity goes on)."""

    action: Literal["velocity"]
    steps: Annotated[list[VelocityStep], Field(min_length=1, max_length=100)]
    min_altitude_m: Altitude = 2.0
    max_altitude_m: Altitude = 30.0

    @model_validator(mode="after")
    def _fits(self) -> Velocity:
        if self.min_altitude_m >= self.max_altitude_m:
            raise ValueError("min_altitude_m must be below max_altitude_m")
        total = sum(step.duration_s for step in self.steps)
        if total > self.expected_s:
            raise ValueError(f"the steps last {total:g} s, more than expected_s ({self.expected_s:g} s)")
        return self


class Land(_Action):
    action: Literal["land"]


class Return(_Action):
    action: Literal["return"]


class LandOnUgv(_Action):
    action: Literal["land_on_ugv"]


class UgvDrive(_Action):
    """Drive at a constant velocity (heading from north, clockwise) for a time, then stop."""

    action: Literal["ugv_drive"]
    speed_m_s: Annotated[float, Field(ge=0, le=5)]
    heading_deg: Annotated[float, Field(ge=-360, le=360)] = 0.0
    duration_s: Pos


class UgvGoto(_Action):
    action: Literal["ugv_goto"]
    north_m: float
    east_m: float
    speed_m_s: Annotated[float, Field(gt=0, le=5)] = 1.0


UavAction = Annotated[
    Takeoff | Goto | Hold | Velocity | Land | Return | LandOnUgv, Field(discriminator="action")
]
UgvAction = Annotated[UgvDrive | UgvGoto, Field(discriminator="action")]
FLYING = ("goto", "hold", "velocity", "land", "return", "land_on_ugv")


# -- robots, camera, marker, landing ----------------------------------------------------------------
class Camera(_Strict):
    """The UAV's downward camera: where its frames come from and its geometry."""

    url: str = "http://127.0.0.1:8090/camera.mjpg"  # or a device, a file, a folder, a pipeline
    latency_s: NonNeg = 0.03  # for cameras that stamp nothing: capture -> reception
    calibration: Path | None = None  # OpenCV calibration file; without it, a pinhole of:
    width_px: Annotated[int, Field(ge=64, le=8192)] = 640
    height_px: Annotated[int, Field(ge=48, le=8192)] = 480
    hfov_deg: Annotated[float, Field(gt=10, lt=170)] = 82.0
    mount_offset_m: tuple[float, float, float] = (0.0, 0.0, -0.10)  # body FRD from the reference point


class Uav(_Strict):
    connection: str = "udpin://0.0.0.0:14540"
    system_id: Annotated[int, Field(ge=1, le=255)] = 1
    camera: Camera = Camera()
    emergency: Literal["hold_then_land", "return"] = "hold_then_land"
    actions: list[UavAction] = []


class Ugv(_Strict):
    connection: str = "udpin://0.0.0.0:14541"
    system_id: Annotated[int, Field(ge=1, le=255)] = 2
    deck_height_m: NonNeg = 0.39  # the deck's top above the UGV's GPS altitude (0: a pad on the ground)
    # the fastest the deck moves while the UAV lands on it (or the fastest ugv_drive, if faster):
    # what the preflight holds PX4's speed limits and land detector against
    max_speed_m_s: Annotated[float, Field(ge=0, le=30)] = 1.0
    # the UAV's emergency never lands closer than this to the UGV's centre line: over or near the
    # UGV, it moves this far aside first (half the UGV's width, the UAV's own radius, and a margin)
    clearance_m: Annotated[float, Field(ge=1.0, le=10)] = 2.5
    # landing.strategy px4_precland: PX4's touchdown this close to the marker's centre is on the deck
    # (the app does not steer it: the Husky's half-width)
    deck_radius_m: Annotated[float, Field(gt=0.05, le=5)] = 0.33
    actions: list[UgvAction] = []


class NestedMarker(_Strict):
    id: Annotated[int, Field(ge=0)] = 3
    size_m: Pos = 0.06


class Marker(_Strict):
    dictionary: str = "DICT_4X4_50"
    id: Annotated[int, Field(ge=0)] = 16
    size_m: Pos = 0.4
    nested: NestedMarker | None = NestedMarker()


PRECLAND_PARAM_PREFIXES = ("PLD_", "LTEST_")  # PX4's precision landing and its estimator
# their INT32 ones (src/modules/navigator/precland_params.c, src/modules/landing_target_estimator/
# landing_target_estimator_params.c); the others are REAL32
PRECLAND_INTEGER = frozenset({"PLD_MAX_SRCH", "LTEST_MODE", "LTEST_SENS_ROT"})
# the estimator's sensor geometry, read at its start only (landing_target_estimator_params.c)
REBOOT_ONLY = frozenset({"LTEST_SENS_ROT", "LTEST_SENS_POS_X", "LTEST_SENS_POS_Y", "LTEST_SENS_POS_Z"})
Px4ParamName = Annotated[str, Field(pattern=r"^[A-Z][A-Z0-9_]{0,15}$")]


class Landing(_Strict):
    """How the UAV lands on the deck: ``offboard`` (this project's landing: velocity setpoints at
    100 Hz) or ``px4_precland`` (the same approach and camera, then PX4's precision landing fed the
    tag as LANDING_TARGET in ``target_form``, with ``px4_params`` set before arming)."""

    preset: str = "default"
    overrides: dict = {}
    strategy: Literal["offboard", "px4_precland"] = "offboard"
    target_form: Literal["local_ned", "angular"] = "local_ned"
    px4_params: dict[Px4ParamName, float] = {}

    @model_validator(mode="after")
    def _precland_only(self) -> Landing:
        wrong = [n for n in self.px4_params if not n.startswith(PRECLAND_PARAM_PREFIXES)]
        if wrong:
            raise ValueError(f"px4_params: {wrong[0]!r} is not a precision landing's (PLD_*, LTEST_*)")
        reboot = sorted(REBOOT_ONLY & self.px4_params.keys())
        if reboot:
            raise ValueError(f"px4_params: {reboot[0]} acts only after PX4 reboots: set it on the vehicle")
        geometry = sorted(n for n in self.px4_params if n.startswith("LTEST_SCALE_"))
        if geometry and self.target_form == "angular":
            raise ValueError(
                f"px4_params: the angular form is sent for PX4's estimator as it is, not {geometry[0]}"
            )
        given = self.px4_params
        fractional = [n for n in sorted(PRECLAND_INTEGER & given.keys()) if not given[n].is_integer()]
        if fractional:
            raise ValueError(f"px4_params: {fractional[0]} is an integer parameter")
        if self.strategy != "px4_precland" and (self.target_form != "local_ned" or self.px4_params):
            raise ValueError("target_form and px4_params apply to strategy px4_precland only")
        return self

    @model_validator(mode="after")
    def _known(self) -> Landing:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; known: {', '.join(PRESETS)}")
        unknown = set(self.overrides) - set(LandingParams.model_fields)
        if unknown:
            raise ValueError(f"unknown landing parameter(s): {', '.join(repr(n) for n in sorted(unknown))}")
        try:
            self.params()
        except ValidationError as err:
            e = err.errors()[0]
            where = "".join(f"{x}: " for x in e["loc"][:1])  # a field's, or none for a rule between two
            raise ValueError(f"overrides: {where}{e['msg']}") from None
        return self

    def params(self) -> LandingParams:
        return preset(self.preset, **self.overrides)


class Mission(_Strict):
    version: Literal[1]
    name: str = "mission"
    uav: Uav = Uav()
    ugv: Ugv = Ugv()
    marker: Marker = Marker()
    landing: Landing = Landing()

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data):
        if isinstance(data, dict):
            if "actions" in data:
                raise ValueError("actions belong to a robot: uav.actions or ugv.actions")
            known = {"version", "name", "marker", "landing", *ROBOTS}
            unknown = [k for k in data if k not in known]
            if unknown:
                raise ValueError(
                    f"unknown robot or section {unknown[0]!r}; known: {', '.join(sorted(known))}"
                )
        return data

    @model_validator(mode="after")
    def _order(self) -> Mission:
        if not self.uav.actions and not self.ugv.actions:
            raise ValueError("no actions: give uav.actions or ugv.actions")
        kinds = [a.action for a in self.uav.actions]
        if kinds.count("land_on_ugv") > 1 or ("land_on_ugv" in kinds and kinds[-1] != "land_on_ugv"):
            raise ValueError("uav.actions: land_on_ugv can only be the last action")
        if kinds and kinds[0] != "takeoff" and any(k in FLYING for k in kinds):
            raise ValueError("uav.actions: the first action must be takeoff")
        return self

    @property
    def timeouts_s(self) -> float:
        """The longest the actions can take by their own timeouts (each robot's in order, both at once)."""
        return max(sum(a.timeout_s for a in self.uav.actions), sum(a.timeout_s for a in self.ugv.actions))

    def with_preset(self, name: str) -> Mission:
        return self.model_copy(update={"landing": self.landing.model_copy(update={"preset": name})})


def _explain(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid mission file"]
    for e in err.errors():
        parts = [p for p in e["loc"] if not str(p).startswith("function-")]
        # a key that is not a plain name (empty, spaces, a line break) is shown quoted, on its line
        loc = ".".join(str(p) if isinstance(p, int) or str(p).isidentifier() else repr(p) for p in parts)
        loc = loc or "(top level)"
        got = e.get("input")
        shown = "" if isinstance(got, dict | list) or got is None else f" (got {got!r})"
        lines.append(f"  {loc}: {e['msg'].removeprefix('Value error, ')}{shown}")
    return "\n".join(lines)


def parse_mission(data: object, source: str = "mission") -> Mission:
    if not isinstance(data, dict):
        raise MissionError(f"{source}: a mission file is a YAML mapping")
    try:
        return Mission.model_validate(data)
    except ValidationError as err:
        raise MissionError(_explain(source, err)) from None


def shipped_missions() -> list[str]:
    """The names of the missions shipped with the package (offboard_lander/missions/NAME.yaml)."""
    folder = resources.files("offboard_lander") / "missions"
    return sorted(f.name.removesuffix(".yaml") for f in folder.iterdir() if f.name.endswith(".yaml"))


def shipped_mission(name: str) -> Path:
    """The path of a shipped mission, wherever the package is installed."""
    if name not in shipped_missions():
        raise MissionError(f"no shipped mission named {name!r}; shipped: {', '.join(shipped_missions())}")
    return Path(str(resources.files("offboard_lander") / "missions" / f"{name}.yaml"))


def load_mission(path: str | Path) -> Mission:
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise MissionError(f"{p}: cannot read the mission file: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise MissionError(f"{p}: not valid YAML: {err}") from None
    except UnicodeDecodeError:
        raise MissionError(f"{p}: not a text file") from None
    mission = parse_mission(data, str(p))
    cal = mission.uav.camera.calibration
    if cal is not None and not cal.is_absolute():  # relative to the mission file
        camera = mission.uav.camera.model_copy(update={"calibration": p.parent / cal})
        mission = mission.model_copy(update={"uav": mission.uav.model_copy(update={"camera": camera})})
    return mission
