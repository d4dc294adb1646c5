"""The world file: YAML, parsed and validated once into typed values.

Every field has a default, so an empty file (or none) is the paper's scenario: the UAV resting on
the UGV's deck at (0, 0), and the UGV driving north at 0.4 m/s from 3 s after the UAV lifts off.
A bad file raises WorldFileError naming the file, the field path and what was expected.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from .airframes import AirframeName
from .errors import WorldFileError
from .fault_spec import Fault
from .params import PX4_DEFAULTS

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Finite(_Strict):
    model_config = ConfigDict(allow_inf_nan=False)  # with _Strict's: every number finite


class Home(_Strict):
    """PX4 SITL's default home."""

    lat_deg: Annotated[float, Field(ge=-90, le=90)] = 47.397742
    lon_deg: Annotated[float, Field(ge=-180, le=180)] = 8.545594
    alt_amsl_m: float = 488.0


class EstimatorErrorSpec(_Strict):
    enabled: bool = True
    pos_horizontal_sigma_m: NonNegFloat = 0.3
    pos_vertical_sigma_m: NonNegFloat = 0.3
    vel_horizontal_sigma_m_s: NonNegFloat = 0.05
    vel_vertical_sigma_m_s: NonNegFloat = 0.05
    correlation_time_s: PositiveFloat = 20.0
    pos_correlation_time_s: PositiveFloat | None = None  # the position's, if not correlation_time_s
    ground_converge_m_s: NonNegFloat = 0.0  # on the ground the height is pulled to the truth this fast


class AttitudeErrorSpec(_Finite):
    """What PX4's EKF reports for the attitude, against the truth: a slow bias per axis (Gauss-Markov)
    and white noise on every sample, a few tenths of a degree (ideal: ``enabled: false``)."""

    enabled: bool = True
    bias_sigma_deg: NonNegFloat = 0.3  # roll, pitch
    yaw_bias_sigma_deg: NonNegFloat = 0.5
    correlation_time_s: PositiveFloat = 30.0
    noise_sigma_deg: NonNegFloat = 0.05


class UavStart(_Strict):
    north_m: float = 0.0
    east_m: float = 0.0
    yaw_deg: float = 0.0
    on_ugv: bool = True  # rest on the UGV's deck (north/east are then offsets on the deck)


def _known_params(params: dict[str, float]) -> dict[str, float]:
    for name in params:
        if name not in {p.name for p in PX4_DEFAULTS}:
            raise ValueError(f"unknown PX4 parameter {name!r}")
    return params


Px4Params = Annotated[dict[str, float], AfterValidator(_known_params)]  # PX4 parameters by name


class ContactSpec(_Strict):
    """The UAV's feet on a surface (sim_autopilot/contact.py): Coulomb friction, and the landing
    gear as a damped spring (its static deflection under the weight, its damping ratio)."""

    friction: Annotated[float, Field(gt=0, le=2.0)] = 0.6  # rubber feet on a painted deck
    damping_ratio: Annotated[float, Field(gt=0, le=2.0)] = 0.3  # an impact bounces back about a third
    deflection_m: Annotated[float, Field(ge=0.001, le=0.05)] = 0.005


class UavSpec(_Strict):
    airframe: AirframeName = AirframeName.X500
    start: UavStart = UavStart()
    params: Px4Params = {}
    estimator_error: EstimatorErrorSpec = EstimatorErrorSpec()
    attitude_error: AttitudeErrorSpec = AttitudeErrorSpec()
    contact: ContactSpec = ContactSpec()
    ready_after_s: NonNegFloat = 3.7  # PX4's preflight checks pass this long after boot
    healthy: bool = True  # False: the preflight checks never pass (arming is refused)


class UgvShapeSpec(_Strict):
    """A Clearpath Husky A200 by default."""

    length_m: PositiveFloat = 0.990
    width_m: PositiveFloat = 0.670
    height_m: NonNegFloat = 0.390  # 0: a landing pad on the ground
    max_speed_m_s: PositiveFloat = 1.0
    max_accel_m_s2: PositiveFloat = 1.0
    max_yaw_rate_deg_s: PositiveFloat = 115.0


class UgvStart(_Strict):
    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = 0.0


class Constant(_Strict):
    type: Literal["constant"]
    speed_m_s: float
    duration_s: PositiveFloat


class Turn(_Strict):
    type: Literal["turn"]
    speed_m_s: float
    rate_deg_s: float
    duration_s: PositiveFloat


class Accelerate(_Strict):
    type: Literal["accelerate"]
    to_speed_m_s: float
    accel_m_s2: PositiveFloat


class Stop(_Strict):
    type: Literal["stop"]
    duration_s: PositiveFloat


class Waypoints(_Strict):
    type: Literal["waypoints"]
    points: Annotated[list[tuple[float, float]], Field(min_length=1)]
    speed_m_s: PositiveFloat


Segment = Annotated[Constant | Turn | Accelerate | Stop | Waypoints, Field(discriminator="type")]


class MotionStart(_Strict):
    """When the scripted motion begins: at a time, or some seconds after the UAV lifts off."""

    at_s: NonNegFloat | None = None
    after_uav_liftoff_s: NonNegFloat | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> MotionStart:
        if (self.at_s is None) == (self.after_uav_liftoff_s is None):
            raise ValueError("give exactly one of at_s or after_uav_liftoff_s")
        return self


class Motion(_Strict):
    start: MotionStart = MotionStart(after_uav_liftoff_s=3.0)
    loop: bool = False
    segments: list[Segment] = [Constant(type="constant", speed_m_s=0.4, duration_s=3600.0)]


class GpsNoise(_Finite):
    """The UGV's reported position: a slow bias (Gauss-Markov), realistically about 1 m across and
    1.5 m in altitude (a GPS's vertical error is about 1.5 times its horizontal one); its velocity:
    a slow bias and white noise on every report (a GPS's Doppler speed, about 5 cm/s)."""

    sigma_m: NonNegFloat = 1.0
    alt_sigma_m: NonNegFloat = 1.5
    correlation_time_s: PositiveFloat = 60.0
    vel_sigma_m_s: NonNegFloat = 0.05
    vel_noise_sigma_m_s: NonNegFloat = 0.05


class NestedMarker(_Strict):
    id: Annotated[int, Field(ge=0)] = 3
    size_m: PositiveFloat = 0.06


class MarkerSpec(_Strict):
    """The ArUco marker on the deck (used by the camera)."""

    dictionary: str = "DICT_4X4_50"
    id: Annotated[int, Field(ge=0)] = 16  # 16 has a white centre: a nested marker fits there
    size_m: PositiveFloat = 0.4
    border_m: Annotated[float, Field(ge=0.1)] = 0.1
    offset_forward_m: float = 0.0
    offset_right_m: float = 0.0
    nested: NestedMarker | None = NestedMarker()


class UgvSpec(_Strict):
    shape: UgvShapeSpec = UgvShapeSpec()
    start: UgvStart = UgvStart()
    motion: Motion | None = Motion()  # None: no script; the UGV is driven over MAVLink only
    gps: GpsNoise = GpsNoise()
    marker: MarkerSpec = MarkerSpec()
    params: Px4Params = {}

    @model_validator(mode="after")
    def _marker_fits(self) -> UgvSpec:
        m = self.marker
        half = m.size_m / 2 + m.border_m
        if abs(m.offset_forward_m) + half > self.shape.length_m / 2 + 1e-9 or (
            abs(m.offset_right_m) + half > self.shape.width_m / 2 + 1e-9
        ):
            raise ValueError("the marker with its border does not fit on the deck")
        return self


Distortion = tuple[float, float, float, float, float]  # OpenCV's k1, k2, p1, p2, k3


class CalibrationErrorSpec(_Finite):
    """How the calibration the lander is given differs from the true lens, drawn per seed: what a
    careful checkerboard calibration leaves (ideal: ``enabled: false``, the truth itself)."""

    enabled: bool = True
    focal_sigma: NonNegFloat = 0.005  # relative, fx and fy together
    principal_point_sigma_px: NonNegFloat = 1.0
    distortion_sigma: tuple[NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat] = (
        0.004, 0.002, 0.0002, 0.0002, 0.0,
    )  # fmt: skip


class CameraSpec(_Finite):
    """The UAV's downward camera, rigidly mounted under the body (tilts with it): a lens with
    distortion, mounted a little off true, and a calibration that is close to the truth. Each
    imperfection can be set to ideal (a pinhole, perfectly aligned, perfectly calibrated, frames
    stamped with their true capture time, the ground a flat sliding texture)."""

    width_px: Annotated[int, Field(ge=64, le=4096)] = 640
    height_px: Annotated[int, Field(ge=48, le=4096)] = 480
    hfov_deg: Annotated[float, Field(gt=10, lt=170)] = 82.0  # fx = fy = 368.1 px at 640 px
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 30.0
    mount_offset_m: tuple[float, float, float] = (0.0, 0.0, -0.10)  # body FRD, from the UAV's reference point
    # the true lens: mildly barrel-distorting, as a wide-angle board camera's (0: a pinhole)
    distortion: Distortion = (-0.08, 0.012, 0.0004, -0.0003, 0.0)
    misalignment_sigma_deg: NonNegFloat = 0.6  # per axis, drawn per seed (about 1 degree in all)
    calibration_error: CalibrationErrorSpec = CalibrationErrorSpec()
    # capture -> frame out of the stream, on average: the missions configure 0.03 s, so the lander's
    # host-stamped capture times are 8 ms late, and the latency jitters by latency_jitter_s (sd)
    latency_s: NonNegFloat = 0.038
    latency_jitter_s: NonNegFloat = 0.003
    # frames carry their true capture time (the stream's X-Capture-Time, the in-process camera's
    # vehicle clock); without it (a real camera) the lander stamps them on arrival minus its latency_s
    stamps_capture_time: bool = False
    perspective_ground: bool = True  # the ground seen through the camera's pose (False: a sliding texture)
    exposure_s: NonNegFloat = 0.008  # motion blur: the image motion during this time
    noise_sigma: NonNegFloat = 3.0  # grey levels (0-255)
    jpeg_quality: Annotated[int, Field(ge=10, le=100)] = 85

    @model_validator(mode="after")
    def _lens_folds_nowhere(self) -> CameraSpec:
        """The lens's radial distortion must grow with the radius until the image it makes reaches
        past the frame's corner (1.1 times its normalised radius): a polynomial that folds back
        before has corners that no point of the scene reaches, and is no lens."""
        k1, k2, _, _, k3 = self.distortion
        corner = math.hypot(self.width_px / 2, self.height_px / 2) / (
            (self.width_px / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        )
        r = 0.0
        while r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6) < 1.1 * corner:
            r += 0.002
            if 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6 <= 0:  # d(r (1 + k1 r² ...))/dr
                raise ValueError(
                    f"distortion {list(self.distortion)} folds back at a normalised radius of "
                    f"{r:.2f}, before its image reaches 1.1 x the frame's corner ({corner:.2f})"
                )
        return self


class WindSpec(_Strict):
    mean_north_m_s: float = 0.0
    mean_east_m_s: float = 0.0
    gust_sigma_m_s: NonNegFloat = 0.3
    gust_time_s: PositiveFloat = 3.0


# PX4's default stream rates on the onboard/API link (tests/data/px4_sih/facts.md, section 1), Hz
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "SYSTEM_TIME": 1.0,
    "GPS_RAW_INT": 8.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 50.0,
    "VFR_HUD": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "ALTITUDE": 10.0,
    "DISTANCE_SENSOR": 10.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
    "ESTIMATOR_STATUS": 1.0,
}


class TelemetrySpec(_Strict):
    rates_hz: dict[str, NonNegFloat] = {}

    @field_validator("rates_hz")
    @classmethod
    def _known(cls, v: dict[str, float]) -> dict[str, float]:
        for name, rate in v.items():
            if name not in DEFAULT_RATES_HZ:
                raise ValueError(f"unknown stream {name!r}; known: {', '.join(DEFAULT_RATES_HZ)}")
            if name == "HEARTBEAT" and rate != 1.0:
                raise ValueError("PX4's HEARTBEAT rate is fixed at 1 Hz")
        return v

    def rates(self) -> dict[str, float]:
        return {**DEFAULT_RATES_HZ, **self.rates_hz}


class LockstepSpec(_Strict):
    """What the real-time path costs the lander, spent in lockstep's virtual time as ``fly`` spends
    it in real time (each 0 or false: free, as an infinitely fast computer and network would make
    it). The real-time simulator ignores this section: there the costs are real.
    Measured on a 2-core x86_64 VM: scripts/bench_vision.py (the detection's cost model, the decode)
    and scripts/bench_telemetry_latency.py (the telemetry's age at the lander's loop)."""

    jpeg: bool = True  # frames go through JPEG at camera.jpeg_quality, as the MJPEG stream's do
    decode_s: NonNegFloat = 0.0011  # the lander's JPEG decode of a 640x480 frame, before detection
    detect_fixed_s: NonNegFloat = 0.0004  # a detection's time: this, plus ...
    # ... this per megapixel OpenCV searched, a pixel once per threshold window (a full frame: 6 ms)
    detect_s_per_mpx: NonNegFloat = 0.0092
    telemetry_latency_s: Annotated[float, Field(ge=0, le=0.5)] = 0.0013  # PX4's message -> the lander's loop


class WorldConfig(_Strict):
    version: Literal[1] = 1
    seed: int = 1
    physics_hz: Annotated[int, Field(ge=100, le=2000)] = 200
    home: Home = Home()
    uav: UavSpec = UavSpec()
    ugv: UgvSpec = UgvSpec()
    wind: WindSpec = WindSpec()
    telemetry: TelemetrySpec = TelemetrySpec()
    camera: CameraSpec = CameraSpec()
    lockstep: LockstepSpec = LockstepSpec()
    faults: list[Fault] = []

    @field_validator("physics_hz")
    @classmethod
    def _multiple_of_control(cls, v: int) -> int:
        if v % 100:
            raise ValueError("must be an integer multiple of the 100 Hz control rate")
        return v


# the world's idealisations, each switched back on: merged into a world file (deep), a world as the
# simulator's first versions had it (a pinhole perfectly aligned and calibrated, true capture
# times, true attitude, UGV altitude and smooth UGV velocity, a flat ground); for tests that need
# a world that exact
IDEALISED: dict = {
    "uav": {"attitude_error": {"enabled": False}},
    "ugv": {"gps": {"alt_sigma_m": 0.0, "vel_noise_sigma_m_s": 0.0}},
    "camera": {
        "distortion": [0.0] * 5,
        "misalignment_sigma_deg": 0.0,
        "calibration_error": {"enabled": False},
        "latency_s": 0.03,
        "latency_jitter_s": 0.0,
        "stamps_capture_time": True,
        "perspective_ground": False,
    },
    "lockstep": {
        "jpeg": False,
        "decode_s": 0.0,
        "detect_fixed_s": 0.0,
        "detect_s_per_mpx": 0.0,
        "telemetry_latency_s": 0.0,
    },
}


def merged(base: dict, extra: dict) -> dict:
    """``base`` with ``extra`` merged in, mappings deeply (neither is changed)."""
    out = dict(base)
    for k, v in extra.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _format_errors(path: str, err: ValidationError) -> str:
    lines = [f"{path}: invalid world file"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-")) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        got = e.get("input")
        shown = "" if isinstance(got, dict | list) or got is None else f" (got {got!r})"
        lines.append(f"  {loc}: {msg}{shown}")
    return "\n".join(lines)


def parse_world(data: object, source: str = "<world>") -> WorldConfig:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise WorldFileError(f"{source}: a world file is a YAML mapping, got {type(data).__name__}")
    try:
        cfg = WorldConfig.model_validate(data)
    except ValidationError as err:
        raise WorldFileError(_format_errors(source, err)) from None
    for v in (cfg.uav.start.north_m, cfg.uav.start.east_m, cfg.home.alt_amsl_m):
        if not math.isfinite(v):
            raise WorldFileError(f"{source}: positions must be finite numbers")
    return cfg


def load_world(path: str | Path | None) -> WorldConfig:
    """Read and validate a world file; None gives the default world (the paper's scenario)."""
    if path is None:
        return WorldConfig()
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as err:
        raise WorldFileError(f"{p}: cannot read world file: {err.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise WorldFileError(f"{p}: not valid YAML: {err}") from None
    return parse_world(data, str(p))


def bundled_worlds() -> list[str]:
    """The names of the worlds shipped with the package (sim_autopilot/worlds/NAME.yaml)."""
    folder = resources.files("sim_autopilot") / "worlds"
    return sorted(f.name.removesuffix(".yaml") for f in folder.iterdir() if f.name.endswith(".yaml"))


def bundled_world(name: str) -> Path:
    """Path of a world shipped with the package, wherever it is installed."""
    if name not in bundled_worlds():
        raise WorldFileError(f"no bundled world named {name!r}; bundled: {', '.join(bundled_worlds())}")
    return Path(str(resources.files("sim_autopilot") / "worlds" / f"{name}.yaml"))
