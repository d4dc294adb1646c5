"""World files: good ones load, bad ones fail with the file, the field and the reason."""

import pytest
from sim_helpers import run_cli

from sim_autopilot.errors import WorldFileError
from sim_autopilot.world import World
from sim_autopilot.world_file import IDEALISED, WorldConfig, bundled_world, load_world, merged, parse_world

BAD = {
    "yaml syntax": ("uav: {airframe: x500\n", "not valid YAML"),
    "not a mapping": ("- 1\n- 2\n", "YAML mapping"),
    "unknown top-level field": ("wnd: {}\n", "wnd"),
    "unknown airframe": ("uav: {airframe: f450}\n", "uav.airframe"),
    "wrong type": ("seed: lots\n", "seed"),
    "physics rate": ("physics_hz: 450\n", "physics_hz"),
    "negative sigma": ("ugv: {gps: {sigma_m: -1}}\n", "ugv.gps.sigma_m"),
    "unknown segment": ("ugv: {motion: {segments: [{type: teleport}]}}\n", "ugv.motion.segments.0"),
    "segment field missing": ("ugv: {motion: {segments: [{type: constant, speed_m_s: 1}]}}\n", "duration_s"),
    "both starts": ("ugv: {motion: {start: {at_s: 1, after_uav_liftoff_s: 2}}}\n", "exactly one"),
    "unknown param": ("uav: {params: {MPC_FOO: 1}}\n", "MPC_FOO"),
    "marker too big": ("ugv: {marker: {size_m: 0.9}}\n", "does not fit"),
    "latitude": ("home: {lat_deg: 123}\n", "home.lat_deg"),
    "heartbeat rate": ("telemetry: {rates_hz: {HEARTBEAT: 5}}\n", "fixed at 1 Hz"),
    "unknown stream": ("telemetry: {rates_hz: {FOO: 5}}\n", "unknown stream"),
    "a lens that folds back": ("camera: {distortion: [-0.3, 0, 0, 0, 0]}\n", "folds back"),
    "a lens of nan": ("camera: {distortion: [.nan, 0, 0, 0, 0]}\n", "camera.distortion.0"),
    "infinite jitter": ("camera: {latency_jitter_s: .inf}\n", "camera.latency_jitter_s"),
    "a negative residual": (
        "camera: {calibration_error: {distortion_sigma: [-1, 0, 0, 0, 0]}}\n",
        "camera.calibration_error.distortion_sigma.0",
    ),
}


def test_no_file_is_the_papers_scenario():
    cfg = load_world(None)
    assert cfg == WorldConfig()
    assert cfg.uav.start.on_ugv and cfg.ugv.motion.segments[0].speed_m_s == 0.4
    assert cfg.ugv.motion.start.after_uav_liftoff_s == 3.0
    assert (cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_amsl_m) == (47.397742, 8.545594, 488.0)


def test_the_bundled_default_world_spells_out_exactly_the_defaults():
    assert load_world(bundled_world("default")) == WorldConfig()


def test_idealised_puts_every_idealisation_back():
    """IDEALISED's fields, merged into any world, are the ideal values (nothing realistic left)."""
    w = parse_world(merged({"camera": {"hfov_deg": 70.0}}, IDEALISED))
    c = w.camera
    assert c.hfov_deg == 70.0 and not any(c.distortion) and c.misalignment_sigma_deg == 0.0
    assert not c.calibration_error.enabled and c.stamps_capture_time and not c.perspective_ground
    assert c.latency_jitter_s == 0.0 and not w.uav.attitude_error.enabled and w.ugv.gps.alt_sigma_m == 0.0
    realistic = WorldConfig()
    assert any(realistic.camera.distortion) and not realistic.camera.stamps_capture_time


@pytest.mark.parametrize(
    "name", ["default", "car", "sih_quadx", "ugv_0_0", "ugv_0_2", "ugv_0_4", "ugv_0_6", "ugv_0_8", "ugv_1_0"]
)
def test_bundled_worlds_load_and_run(name):
    cfg = load_world(bundled_world(name))
    w = World(cfg)
    w.run_for(1.0)
    if name.startswith("ugv_"):
        speed = int(name[-3]) + int(name[-1]) / 10
        assert cfg.ugv.motion.segments[0].speed_m_s == pytest.approx(speed)


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_world_files_name_the_field(tmp_path, case):
    text, expected = BAD[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(WorldFileError) as err:
        load_world(path)
    assert str(path) in str(err.value)
    assert expected in str(err.value)


def test_missing_world_file(tmp_path):
    with pytest.raises(WorldFileError, match="cannot read"):
        load_world(tmp_path / "nope.yaml")


def test_sim_command_rejects_a_bad_world_before_starting(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("uav: {airframe: f450}\n")
    proc = run_cli("sim", "--world", str(path), "--duration", "1")
    assert proc.returncode == 2
    assert "uav.airframe" in proc.stderr and str(path) in proc.stderr
    assert "Traceback" not in proc.stderr
    assert "simulator ready" not in proc.stdout  # nothing started


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--uav-port", "0"], "--uav-port"),
        (["--uav-port", "70000"], "--uav-port"),
        (["--host", "not-an-ip"], "--host"),
        (["--duration", "-1"], "--duration"),
        (["--uav-port", "15000", "--ugv-port", "15000"], "must differ"),
        (["--calibration-out", "/no/such/folder/cam.yaml"], "--calibration-out"),
        (["--calibration-out", "/proc/cam.yaml"], "cannot be written"),
    ],
)
def test_sim_command_rejects_bad_arguments(args, expected):
    proc = run_cli("sim", *args)
    assert proc.returncode == 2
    assert expected in proc.stderr
    assert "Traceback" not in proc.stderr
