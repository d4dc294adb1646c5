"""The `offboard-lander` command: the composition root.

Only this module may import sim_autopilot, and only lazily, inside the commands that run it.
Bad input ends with a one-line error and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import sys
from pathlib import Path

import click

from . import __version__
from .errors import LanderError
from .vehicle.mavsdk_log import route_mavsdk_logs

EXIT_FAILED = 1  # the mission or the landing failed (the reason is printed)
EXIT_BAD_INPUT = 2  # a bad argument, URL or world file: nothing connected, nothing armed
EXIT_BAD_MISSION = 3  # a bad mission file: nothing connected, nothing armed
EXIT_ABORTED = 4  # aborted by an online command (the UAV held and landed)
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM (offboard stopped, landing commanded)

log = logging.getLogger("offboard_lander")


def _setup_logging(verbose: int) -> None:
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    route_mavsdk_logs()


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def _host(value: str, what: str) -> str:
    try:
        ipaddress.ip_address(value)
    except ValueError:
        raise click.BadParameter(f"{value!r} is not an IP address", param_hint=what) from None
    return value


PORT = click.IntRange(1, 65535)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="offboard-lander")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
def main(verbose: int) -> None:
    """Land a PX4 multirotor on a moving ground vehicle, through MAVSDK offboard control."""
    _setup_logging(verbose)


@main.command()
@click.option(
    "--world", "world_path", type=click.Path(dir_okay=False, path_type=Path), help="World file (YAML)."
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the ground-truth report (JSON) here on exit.",
)
@click.option(
    "--duration", type=click.FloatRange(min=0, min_open=True), help="Stop after this many simulated seconds."
)
@click.option(
    "--uav-port",
    default=14540,
    show_default=True,
    type=PORT,
    help="Where the UAV (system 1) sends; MAVSDK listens here.",
)
@click.option(
    "--ugv-port", default=14541, show_default=True, type=PORT, help="Where the UGV (system 2) sends."
)
@click.option("--gcs-port", type=PORT, help="Also send both vehicles to this port (QGroundControl: 14550).")
@click.option(
    "--camera-port", default=8090, show_default=True, type=PORT, help="The camera's MJPEG stream (HTTP)."
)
@click.option("--no-camera", is_flag=True, help="Do not serve the camera stream.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address the clients listen on.")
@click.option(
    "--bind",
    "bind_host",
    default="127.0.0.1",
    show_default=True,
    help="Address the simulator's sockets bind to.",
)
@click.option(
    "--record-setpoints",
    is_flag=True,
    help="Record setpoint arrival times; the report gets the stream's rate and jitter.",
)
def sim(
    world_path, report_path, duration, uav_port, ugv_port, gcs_port, camera_port, no_camera, host, bind_host,
    record_setpoints,
) -> None:  # fmt: skip
    """Run the built-in simulator in real time: a PX4 quadrotor and a PX4 rover on MAVLink."""
    from sim_autopilot.errors import SimError
    from sim_autopilot.mavlink.server import Ports
    from sim_autopilot.serve import connection_banner, serve
    from sim_autopilot.world_file import load_world

    host = _host(host, "--host")
    bind_host = _host(bind_host, "--bind")
    if len({uav_port, ugv_port, gcs_port} - {None}) != len([p for p in (uav_port, ugv_port, gcs_port) if p]):
        _fail("--uav-port, --ugv-port and --gcs-port must differ")
    try:
        config = load_world(world_path)
    except SimError as err:
        _fail(str(err))
    if report_path is not None and not report_path.parent.exists():
        _fail(f"--report: folder {report_path.parent} does not exist")
    camera = None if no_camera else camera_port
    ports = Ports(uav=uav_port, ugv=ugv_port, gcs=gcs_port, camera=camera, host=host, bind_host=bind_host)

    def ready(server) -> None:
        for line in connection_banner(ports, server):
            click.echo(line)
        click.echo("simulator ready", nl=True)
        sys.stdout.flush()

    try:
        report = asyncio.run(serve(config, ports, duration, report_path, record_setpoints, ready))
    except OSError as err:
        _fail(f"cannot open the simulator's sockets: {err.strerror or err}", EXIT_FAILED)
    except SimError as err:
        _fail(str(err), EXIT_FAILED)
    touchdowns = report["uav"]["touchdowns"]
    click.echo(f"simulator stopped at t={report['sim_time_s']:.1f} s; UAV touchdowns: {len(touchdowns)}")


@main.command()
@click.option("--mission", "mission_path", required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--world", "world_path", type=click.Path(dir_okay=False, path_type=Path), help="World file (YAML)."
)
@click.option("--seed", type=int, help="Override the world's seed.")
@click.option("--preset", "preset_name", help="Override the mission's landing preset (default, paper).")
@click.option(
    "--report", "report_path", type=click.Path(dir_okay=False, path_type=Path), help="Write the report."
)
@click.option(
    "--log",
    "log_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the flight log (CSV, one row per tick, with the simulator's truth).",
)
def trial(mission_path, world_path, seed, preset_name, report_path, log_path) -> None:
    """Fly a mission in lockstep against the simulator (virtual time, real detector on rendered frames)."""
    import cv2

    from sim_autopilot.errors import SimError
    from sim_autopilot.lockstep.runner import run_trial
    from sim_autopilot.world_file import load_world

    from .flightlog import FlightLogError
    from .landing.params import PRESETS
    from .mission.schema import MissionError, load_mission

    try:
        mission = load_mission(mission_path)
    except MissionError as err:
        _fail(str(err), EXIT_BAD_MISSION)
    try:
        world = load_world(world_path)
    except SimError as err:
        _fail(str(err))
    if preset_name is not None:
        if preset_name not in PRESETS:
            _fail(f"--preset: unknown preset {preset_name!r}; known: {', '.join(PRESETS)}")
        mission = mission.with_preset(preset_name)
    if seed is not None:
        world = world.model_copy(update={"seed": seed})
    for option, path in (("--report", report_path), ("--log", log_path)):
        if path is not None and not path.parent.is_dir():
            _fail(f"{option}: folder {path.parent} does not exist")
    cv2.setNumThreads(1)  # a trial runs on one core
    try:
        report = run_trial(world, mission, log_path)
    except FlightLogError as err:
        _fail(str(err), EXIT_FAILED)
    if report_path is not None:
        report_path.write_text(json.dumps(report, indent=2) + "\n")
    summary = {
        **report["metrics"],
        "error": report["lander"]["error"],
        "timeline": report["lander"]["timeline"],
    }
    summary["lockstep"] = report["lockstep"]
    click.echo(json.dumps(summary, indent=2))
    sys.exit(0 if report["metrics"]["success"] else EXIT_FAILED)


@main.command()
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the simulator's report here.",
)
@click.option("--uav-port", default=14540, show_default=True, type=PORT)
@click.option("--ugv-port", default=14541, show_default=True, type=PORT)
def demo(report_path, uav_port, ugv_port) -> None:
    """Start the simulator and fly a short demo flight against it over MAVLink."""
    from .demo import run_demo

    try:
        outcome = asyncio.run(run_demo(uav_port, ugv_port, report_path))
    except LanderError as err:
        _fail(str(err), EXIT_FAILED)
    click.echo(json.dumps(outcome, indent=2))


if __name__ == "__main__":
    main()
