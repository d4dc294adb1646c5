"""The `offboard-lander` command: the composition root.

Only this module and the simulator drivers (trial.py, vehicle/inprocess.py, vision/inprocess_source.py)
import sim_autopilot; this one lazily, inside the commands that run it (`fly` never loads it).
Bad input ends with a one-line error and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
import signal
import sys
from pathlib import Path

import click
import yaml

from . import __version__
from .clock import run_realtime
from .errors import LanderError, PreflightError
from .vehicle.mavsdk_log import route_mavsdk_logs

EXIT_FAILED = 1  # the mission or the landing failed (the reason is printed)
EXIT_BAD_INPUT = 2  # a bad argument, URL or world file: nothing connected, nothing armed
EXIT_BAD_MISSION = 3  # a bad mission file: nothing connected, nothing armed
EXIT_ABORTED = 4  # aborted by an online command (the UAV held and landed)
EXIT_TAKEN_OVER = 5  # the pilot, a ground station or a PX4 failsafe changed a vehicle's mode
EXIT_PREFLIGHT = 6  # PX4's parameters would make the mission end badly: nothing armed (`--set-params`)
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM (the emergency behaviour ran; the output says what was sent)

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


class FileOrShipped(click.ParamType):
    """A file, or the bare name of one shipped with the package (`land`, `px4_sitl`): the shipped
    ones resolve wherever the package is installed, from any folder."""

    def __init__(self, what: str) -> None:
        self.what, self.name = what, f"{what} file"

    def get_metavar(self, param, ctx=None) -> str:
        return "FILE|NAME"

    def _lookup(self):
        if self.what == "mission":
            from .mission.schema import shipped_mission, shipped_missions

            return shipped_missions(), shipped_mission
        from sim_autopilot.world_file import bundled_world, bundled_worlds

        return bundled_worlds(), bundled_world

    def convert(self, value, param, ctx) -> Path:
        path = Path(value)
        if path.exists() or path.suffix or "/" in str(value):
            return path
        names, path_of = self._lookup()
        if str(value) in names:
            if Path(f"{value}.yaml").exists():
                self.fail(f"{value!r} is both a shipped {self.what} and ./{value}.yaml here: "
                          f"give ./{value}.yaml for yours")  # fmt: skip
            return path_of(str(value))
        self.fail(f"{value!r}: no such file, nor a shipped {self.what} of that name ({', '.join(names)})")


MISSION = FileOrShipped("mission")
WORLD = FileOrShipped("world")


def _mission_or_shipped_land(path: Path | None) -> Path:
    """The mission given, or the shipped `land` (wherever the package is installed)."""
    from .mission.schema import shipped_mission

    return path or shipped_mission("land")


@click.group(
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
    epilog="Exit codes: 0 done, 1 failed, 2 bad argument, 3 bad mission file, 4 aborted, 5 taken over "
    "by the pilot or PX4, 6 preflight refused, 130 interrupted. `offboard-lander COMMAND -h` for more.",
)
@click.version_option(__version__, prog_name="offboard-lander")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
def main(verbose: int) -> None:
    """Land a PX4 multirotor on a moving ground vehicle, through MAVSDK offboard control.

    \b
    offboard-lander demo                            # the simulator and a landing, in one command
    offboard-lander sim &                           # the simulator alone (both vehicles, the camera)
    offboard-lander fly --mission land --set-params # fly a mission (a file, or a shipped name)
    offboard-lander trial --mission land --log f.csv && offboard-lander plot f.csv
    offboard-lander tune --budget 30                # tune the landing gains in lockstep
    """
    _setup_logging(verbose)


@main.command(short_help="Run the simulator: a PX4 quadrotor, a PX4 rover, a camera.")
@click.option(
    "--world",
    "world_path",
    type=WORLD,
    help="A world file, or a bundled world's name (default: the paper's, UGV north at 0.4 m/s).",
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
@click.option(
    "--external-uav", "external_url", metavar="udpout:HOST:PORT",
    help="The UAV is a real PX4 SITL (SIH) reached on its GCS link (PX4 SITL instance N: "
    "udpout:127.0.0.1:<18570+N>): serve the UGV and the camera from its ground truth.",
)  # fmt: skip
@click.option(
    "--external-uav-sysid", type=click.IntRange(1, 255), help="The external PX4's system id (default: found)."
)
@click.option(
    "--calibration-out", "calibration_path", type=click.Path(dir_okay=False, path_type=Path),
    help="Write the camera's calibration here (OpenCV YAML: the lens as a careful calibration "
    "measures it) for the mission's uav.camera.calibration.",
)  # fmt: skip
def sim(
    world_path, report_path, duration, uav_port, ugv_port, gcs_port, camera_port, no_camera, host, bind_host,
    record_setpoints, external_url, external_uav_sysid, calibration_path,
) -> None:  # fmt: skip
    """Run the simulator in real time: a PX4 quadrotor, a PX4 rover and a camera.

    Each vehicle is its own MAVLink system, as PX4 SITL would be: `fly` (or QGroundControl on
    --gcs-port) cannot tell them from PX4. It runs until Ctrl-C or --duration.

    \b
    offboard-lander sim                                   # both vehicles simulated
    offboard-lander sim --calibration-out cam.yaml        # and its camera's calibration, for fly
    offboard-lander sim --world px4_sitl \\
        --external-uav udpout:127.0.0.1:18572 --ugv-port 14600   # the UAV: PX4 SITL instance 2
    """
    from sim_autopilot.errors import SimError
    from sim_autopilot.external_uav import parse_external_url
    from sim_autopilot.fault_spec import on_the_uavs_px4
    from sim_autopilot.mavlink.server import Ports
    from sim_autopilot.serve import ExternalUavSpec, connection_banner, serve
    from sim_autopilot.world_file import load_world

    host = _host(host, "--host")
    bind_host = _host(bind_host, "--bind")
    if len({uav_port, ugv_port, gcs_port} - {None}) != len([p for p in (uav_port, ugv_port, gcs_port) if p]):
        _fail("--uav-port, --ugv-port and --gcs-port must differ")
    try:
        config = load_world(world_path)
    except SimError as err:
        _fail(str(err))
    for option, path in (("--report", report_path), ("--calibration-out", calibration_path)):
        if path is not None and not path.parent.exists():
            _fail(f"{option}: folder {path.parent} does not exist")
    if calibration_path is not None:
        from sim_autopilot.world import World

        try:
            World(config).camera.lander_calibration.save(calibration_path)  # the world's seed draws it
        except SimError as err:
            _fail(f"--calibration-out: {err}")
        click.echo(f"camera calibration written to {calibration_path}")
    camera = None if no_camera else camera_port
    ports = Ports(uav=uav_port, ugv=ugv_port, gcs=gcs_port, camera=camera, host=host, bind_host=bind_host)
    external = None
    if external_url is not None:
        try:
            parse_external_url(external_url)
        except SimError as err:
            _fail(str(err))
        external = ExternalUavSpec(external_url, external_uav_sysid)
        real = on_the_uavs_px4(config.faults)
        if real:
            _fail(
                f"{world_path}: faults on the UAV's PX4 ({', '.join(real)}) are the simulator's own PX4's: "
                "with --external-uav the UAV is a real PX4 (the camera's and the UGV's faults still apply)"
            )
    elif external_uav_sysid is not None:
        _fail("--external-uav-sysid: only with --external-uav")

    def ready(server) -> None:
        for line in connection_banner(ports, server):
            click.echo(line)
        click.echo("simulator ready", nl=True)
        sys.stdout.flush()

    try:
        report = run_realtime(serve(config, ports, duration, report_path, record_setpoints, ready, external))
    except OSError as err:
        _fail(f"cannot open the simulator's sockets: {err.strerror or err}", EXIT_FAILED)
    except SimError as err:
        _fail(str(err), EXIT_FAILED)
    touchdowns = report["uav"]["touchdowns"]
    click.echo(f"simulator stopped at t={report['sim_time_s']:.1f} s; UAV touchdowns: {len(touchdowns)}")


@main.command(short_help="Fly a mission in lockstep, faster than real time.")
@click.option("--mission", "mission_path", type=MISSION,
              help="A mission file, or a shipped mission's name (default: the shipped land).")  # fmt: skip
@click.option(
    "--world",
    "world_path",
    type=WORLD,
    help="A world file, or a bundled world's name (default: the paper's, UGV north at 0.4 m/s).",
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
    """Fly a mission in lockstep with the simulator, much faster than real time.

    Virtual time, the real detector on rendered frames; prints the ground-truth metrics and the
    landing's phases, exit 0 when it landed on the deck.

    \b
    offboard-lander trial
    offboard-lander trial --mission land --world ugv_1_0 --seed 3 --preset paper --log f.csv
    """
    import cv2

    from sim_autopilot.errors import SimError
    from sim_autopilot.world_file import load_world

    from .flightlog import FlightLogError
    from .landing.params import PRESETS
    from .mission.vision import vision_pipeline
    from .trial import run_trial

    mission = _load_mission_or_exit(_mission_or_shipped_land(mission_path))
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
    try:
        vision_pipeline(mission, in_thread=False)  # a bad calibration file or marker table fails here
    except LanderError as err:
        _fail(str(err))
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


OUTCOME_EXIT = {
    "completed": 0,
    "failed": EXIT_FAILED,
    "aborted": EXIT_ABORTED,
    "taken over": EXIT_TAKEN_OVER,
    "interrupted": EXIT_INTERRUPTED,
}


def _load_mission_or_exit(path: Path):
    from .mission.schema import MissionError, load_mission

    try:
        return load_mission(path)
    except MissionError as err:
        _fail(str(err), EXIT_BAD_MISSION)


def _run_cancellable(run, realtime_priority: bool = True):
    """Run ``run(interrupts)``: Ctrl-C or SIGTERM cancel it until it routes them elsewhere
    (``Interrupts``); a cancellation before that ends with exit 130."""
    import signal

    from .interrupts import Interrupts

    async def main():
        interrupts = Interrupts(asyncio.current_task())
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: the terminal (ssh) is gone
            loop.add_signal_handler(sig, interrupts)
        return await run(interrupts)

    try:
        return run_realtime(main(), realtime_priority)
    except (asyncio.CancelledError, KeyboardInterrupt):
        _fail("interrupted before the mission started: nothing was armed", EXIT_INTERRUPTED)


@main.command(short_help="Fly a mission against PX4 over MAVLink.")
@click.option("--mission", "mission_path", required=True, type=MISSION,
              help="A mission file, or a shipped mission's name (land, takeoff_land, ...).")  # fmt: skip
@click.option(
    "--connection", help="The UAV's MAVSDK URL (default: the mission's), e.g. udpin://0.0.0.0:14540."
)
@click.option("--ugv", "ugv_url", help="The UGV's MAVSDK URL (default: the mission's).")
@click.option(
    "--camera",
    help="The camera: an MJPEG URL, /dev/videoN or an index, an RTSP/UDP/TCP URL, a GStreamer "
    "pipeline, a video file, a folder of frames (default: the mission's).",
)
@click.option(
    "--system-id", type=click.IntRange(1, 255), help="The UAV's system id (default: the mission's; PX4 SITL "
    "instance N: N+1).",
)  # fmt: skip
@click.option(
    "--deck-height", "deck_height_m", type=click.FloatRange(min=0), metavar="M",
    help="The deck's top above the UGV's GPS altitude (default: the mission's; 0 for a pad on the ground).",
)  # fmt: skip
@click.option(
    "--log", "log_path", type=click.Path(dir_okay=False, path_type=Path), help="Write the flight log (CSV)."
)
@click.option(
    "--command-port", default=14600, show_default=True, type=click.IntRange(0, 65535),
    help="Loopback port for online commands (`offboard-lander command`); 0 for none.",
)  # fmt: skip
@click.option(
    "--normal-priority", is_flag=True,
    help="Keep the setpoint path at normal priority (default: SCHED_FIFO where permitted).",
)  # fmt: skip
@click.option("--set-params", is_flag=True, help="Set the PX4 parameters the preflight recommends.")
def fly(
    mission_path, connection, ugv_url, camera, system_id, deck_height_m, log_path, command_port,
    normal_priority, set_params,
) -> None:  # fmt: skip
    """Fly a mission against PX4 (or `offboard-lander sim`) over MAVLink, in real time.

    Before arming it checks the UAV's PX4 parameters against the mission (`offboard-lander
    preflight`) and does not arm on one that would end it badly (exit 6).

    \b
    offboard-lander fly --mission land --set-params          # against `offboard-lander sim`
    offboard-lander fly --mission my_land.yaml --connection serial:///dev/ttyAMA0:921600 \\
        --ugv udpin://0.0.0.0:14541 --camera /dev/video0 --set-params
    """
    from .fly import FlyOptions, camera_source, fly_mission, needs_camera, with_links
    from .mission.vision import vision_pipeline

    mission = _load_mission_or_exit(mission_path)
    try:
        mission = with_links(mission, connection, ugv_url, camera, system_id, deck_height_m)
        if needs_camera(mission):
            camera_source(mission)  # a specification that cannot be a camera fails here,
            vision_pipeline(mission).close()  # and so do a bad calibration file and marker table
    except LanderError as err:
        _fail(str(err))
    if log_path is not None and not log_path.parent.is_dir():
        _fail(f"--log: folder {log_path.parent} does not exist")
    opts = FlyOptions(
        log_path=log_path,
        command_port=command_port or None,
        realtime_priority=not normal_priority,
        set_params=set_params,
    )
    try:
        result = _run_cancellable(
            lambda interrupts: fly_mission(mission, opts, click.echo, interrupts), opts.realtime_priority
        )
    except PreflightError as err:
        _fail(str(err), EXIT_PREFLIGHT)
    except LanderError as err:
        _fail(str(err), EXIT_FAILED)
    click.echo(f"mission {result.outcome}: {result.reason or 'every action done'}")
    landing = result.landing
    if landing is not None and landing.handed_over_s is not None:
        sent = landing.targets_sent
        click.echo(f"landing: PX4's precision landing took the descent; {sent} LANDING_TARGETs sent")
    if result.emergency:
        click.echo(f"emergency: {'; '.join(result.emergency)}")
    sys.exit(OUTCOME_EXIT[result.outcome])


@main.command()
@click.option("--mission", "mission_path", required=True, type=MISSION,
              help="A mission file, or a shipped mission's name (land, takeoff_land, ...).")  # fmt: skip
@click.option("--connection", help="The UAV's MAVSDK URL (default: the mission's).")
@click.option("--system-id", type=click.IntRange(1, 255), help="The UAV's system id (default: mission's).")
@click.option("--set-params", is_flag=True, help="Set the values it recommends (and read them back).")
def preflight(mission_path, connection, system_id, set_params) -> None:
    """Check the UAV's PX4 parameters against a mission; nothing arms.

    The same check `fly` runs before arming.

    Exit 0 when nothing would make the mission end badly, 6 otherwise.

    \b
    offboard-lander preflight --mission land --connection udpin://0.0.0.0:14540
    offboard-lander preflight --mission my_land.yaml --connection serial:///dev/ttyAMA0:921600 --set-params
    """
    from .fly import check_uav_params, with_links

    mission = _load_mission_or_exit(mission_path)
    try:
        mission = with_links(mission, connection, None, None, system_id)
    except LanderError as err:
        _fail(str(err))
    try:
        _run_cancellable(lambda _: check_uav_params(mission, set_params, click.echo), realtime_priority=False)
    except PreflightError as err:
        _fail(str(err), EXIT_PREFLIGHT)
    except LanderError as err:
        _fail(str(err), EXIT_FAILED)


@main.command()
@click.argument("what", type=click.Choice(["abort", "land", "pause", "resume", "replace", "status"]))
@click.argument("mission_path", required=False, type=MISSION)
@click.option(
    "--port", default=14600, show_default=True, type=PORT, help="The command port of the running fly."
)
def command(what, mission_path, port) -> None:
    """Send a command to a running `fly` on this machine.

    abort: the mission's emergency (hold, then land or return), the run ends "aborted" (exit 4).
    land: land where it is, at once; the run ends "aborted" too. pause: the UAV holds, the UGV
    stops; resume runs the interrupted actions again from their start. replace NEW.yaml: stop the
    current actions (a landing too) and run the new file's, with its landing, emergency and deck
    height. status: what runs now.

    \b
    offboard-lander command status
    offboard-lander command replace takeoff_land --port 14600
    """
    from .mission.commands import CommandError, send_command

    request: dict = {"command": what}
    if what == "replace":
        if mission_path is None:
            _fail("replace needs a mission file: offboard-lander command replace NEW.yaml")
        _load_mission_or_exit(mission_path)  # refuse a bad file here, before it reaches the flight
        request["mission"] = str(mission_path.resolve())
    elif mission_path is not None:
        _fail(f"{what} takes no mission file")
    try:
        reply = asyncio.run(send_command(port, request))
    except CommandError as err:
        _fail(str(err), EXIT_FAILED)
    if not reply.get("ok"):
        _fail(f"refused: {reply.get('error')}", EXIT_FAILED)
    click.echo(reply.get("reply", "ok"))


@main.command(short_help="Start the simulator and land on its UGV.")
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the simulator's ground-truth report here.",
)
@click.option(
    "--mission", "mission_path", type=MISSION,
    help="A mission file, or a shipped mission's name (default: the shipped land).",
)  # fmt: skip
@click.option(
    "--log", "log_path", type=click.Path(dir_okay=False, path_type=Path), help="Write the flight log (CSV)."
)
@click.option(
    "--world", "world_path", type=WORLD,
    help="A world file, or a bundled world's name (default: the paper's, UGV north at 0.4 m/s).",
)  # fmt: skip
def demo(report_path, mission_path, log_path, world_path) -> None:
    """Start the simulator and land on its UGV over MAVLink, in real time.

    The very path of `fly` (MAVSDK, the camera stream); the outcome comes from the simulator's
    ground truth. About a minute.

    \b
    offboard-lander demo
    offboard-lander demo --world ugv_1_0 --log demo.csv && offboard-lander plot demo.csv
    """
    from sim_autopilot.errors import SimError
    from sim_autopilot.world_file import load_world

    from .demo import run_demo
    from .fly import needs_camera

    mission = _load_mission_or_exit(_mission_or_shipped_land(mission_path))
    for option, path in (("--report", report_path), ("--log", log_path)):
        if path is not None and not path.parent.is_dir():
            _fail(f"{option}: folder {path.parent} does not exist")
    if world_path is not None:
        try:
            load_world(world_path)  # a bad world file fails here, not in the simulator's process
        except SimError as err:
            _fail(str(err))
    try:
        outcome = _run_cancellable(
            lambda interrupts: run_demo(mission, report_path, log_path, world_path, click.echo, interrupts)
        )
    except LanderError as err:
        _fail(str(err), EXIT_FAILED)
    click.echo(json.dumps(outcome, indent=2))
    ok = outcome["mission"] == "completed" and (
        outcome["landed on the UGV's deck"] or not needs_camera(mission)
    )
    sys.exit(0 if ok else EXIT_FAILED)


def _speeds(value: str) -> list[float] | None:
    if value.strip() == "world":
        return None
    try:
        speeds = [float(x) for x in value.split(",") if x.strip()]
    except ValueError:
        raise click.BadParameter(f"{value!r}: a comma-separated list of speeds in m/s, or 'world'") from None
    if not speeds or any(not 0 <= v <= 5 for v in speeds):
        raise click.BadParameter(f"{value!r}: speeds between 0 and 5 m/s")
    return speeds


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """A sweep stopped by SIGTERM (a scheduler, a shutdown) keeps what it finished, as on Ctrl-C."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _engine_options(command):
    """Where a sweep's trials run (bench/engines.py)."""
    workers = "Trials at once, one per core (default: every core here, or the cluster's)."
    address = "Ray: auto, or the head's HOST:PORT (default: a Ray instance here, for the run)."
    command = click.option("--workers", type=click.IntRange(1, 1024), help=workers)(command)
    command = click.option("--address", help=address)(command)
    engine = click.option("--engine", "engine_name", type=click.Choice(["local", "ray"]), default="local",
                          show_default=True, help="A process pool here, or a Ray cluster.")  # fmt: skip
    return engine(command)


@main.command()
@click.option("--mission", "mission_path", type=MISSION,
              help="The mission tuned: a file or a shipped name (default: the shipped land).")  # fmt: skip
@click.option("--world", "world_paths", multiple=True, type=WORLD,
              help="World file(s) or bundled names (default: the paper's). Repeatable.")  # fmt: skip
@click.option("--speeds", default="0,0.4,1.0", show_default=True,
              help="UGV speeds north (m/s) per world, or 'world': the worlds' own motion.")  # fmt: skip
@click.option(
    "--seeds", default=2, show_default=True, type=click.IntRange(1, 1000), help="Seeds per scenario."
)
@click.option("--held-out", default=3, show_default=True, type=click.IntRange(0, 1000),
              help="Seeds (not tuned on) to compare the start and the best on.")  # fmt: skip
@click.option("--budget", default=30, show_default=True, type=click.IntRange(1, 100000),
              help="Candidates in the study, earlier runs' and other processes' included.")  # fmt: skip
@click.option("--seed", "sampler_seed", default=0, show_default=True, type=click.IntRange(0, 2**32 - 1),
              help="The optimiser's seed (give each process sharing a study its own).")  # fmt: skip
@click.option("--vertical", is_flag=True, help="Also tune the vertical gain and the descent rate.")
@click.option("--out", "out_path", default="gains.yaml", show_default=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="The YAML snippet (a mission's landing section); all candidates: OUT.json.")  # fmt: skip
@click.option("--storage", help="Optuna's RDB storage URL: sqlite:///FILE.db, postgresql://..., mysql://... "
              "(default: sqlite:///OUT.db beside the output).")  # fmt: skip
@click.option("--study", "study_name", help="The study's name in the storage (default: OUT's name).")
@_engine_options
def tune(
    mission_path, world_paths, speeds, seeds, held_out, budget, sampler_seed, vertical, out_path, storage,
    study_name, engine_name, address, workers,
):  # fmt: skip
    """Tune the landing gains over lockstep landings.

    Optuna's TPE from the paper's gains, scored on ground-truth touchdown error and time;
    writes the best as a mission's landing section. The study lives in Optuna's storage: the same
    command resumes it after a Ctrl-C, several processes (on several machines, through one
    PostgreSQL or MySQL URL) share it, and `optuna-dashboard STORAGE` shows it.

    \b
    offboard-lander tune --budget 30 --out gains.yaml
    offboard-lander tune --world sih_quadx --speeds 0,0.4,1.0 --seeds 3 --vertical
    offboard-lander tune --engine ray --address auto --storage postgresql://host/tuning --study pid
    """
    import optuna
    from sqlalchemy.exc import SQLAlchemyError

    from sim_autopilot.errors import SimError
    from sim_autopilot.world_file import load_world

    from .bench.engines import open_engine
    from .errors import SweepError
    from .trial import scenario_trial
    from .tuning.run import run_tuning

    mission = _load_mission_or_exit(_mission_or_shipped_land(mission_path))
    try:
        speed_list = _speeds(speeds)
    except click.BadParameter as err:
        _fail(f"--speeds: {err.message}")
    worlds = []
    for path in world_paths:
        try:
            load_world(path)
            worlds.append(yaml.safe_load(path.read_text()))
        except SimError as err:
            _fail(str(err))
    if not out_path.parent.is_dir():
        _fail(f"--out: folder {out_path.parent} does not exist")
    storage = storage or f"sqlite:///{out_path.resolve().with_suffix('.db')}"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        with _sigterm_as_ctrl_c(), open_engine(engine_name, address, workers) as engine:
            result = run_tuning(mission, worlds or [{}], speed_list, seeds, held_out, budget, engine,
                                sampler_seed, vertical, out_path, storage, study_name or out_path.stem,
                                scenario_trial, click.echo)  # fmt: skip
    except SweepError as err:
        _fail(str(err))
    except (SQLAlchemyError, optuna.exceptions.OptunaError) as err:  # the storage, failing after it opened
        _fail(f"--storage {storage}: {err}", EXIT_FAILED)
    except KeyboardInterrupt:
        result = None
    if result is None or result.interrupted:
        _fail(f"interrupted: the candidates scored are kept in {storage}; the same command resumes",
              EXIT_INTERRUPTED)  # fmt: skip


@main.command(short_help="Run the landing benchmark and the fault matrix at scale.")
@click.option("--rows", default="paper,beyond,faults", show_default=True,
              help="Comma-separated: paper, beyond, car (the landing rows by group), faults (the fault "
              "matrix); or all.")  # fmt: skip
@click.option("--presets", default="default,paper", show_default=True,
              help="Landing presets, comma-separated.")  # fmt: skip
@click.option("--seeds", default=20, show_default=True, type=click.IntRange(1, 100000),
              help="Seeds per row and preset.")  # fmt: skip
@click.option("--first-seed", default=101, show_default=True, type=click.IntRange(0, 2**31),
              help="The first seed (the gains were tuned on seeds 1-4).")  # fmt: skip
@click.option("--faults", "fault_kinds", default=None,
              help="The fault matrix's faults, comma-separated (default: all; none: no fault).")  # fmt: skip
@click.option("--speeds", default="0,0.4,1.0", show_default=True,
              help="The fault matrix's UGV speeds north (m/s).")  # fmt: skip
@click.option("--out", "out_path", default="out/bench.json", show_default=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="The result (JSON); the tables beside it, OUT.md.")  # fmt: skip
@click.option("--cache", "cache_path", type=click.Path(dir_okay=False, path_type=Path),
              help="The finished trials, for a run to resume (default: OUT.cache.jsonl).")  # fmt: skip
@_engine_options
def bench(rows, presets, seeds, first_seed, fault_kinds, speeds, out_path, cache_path, engine_name, address,
          workers):  # fmt: skip
    """Run the landing benchmark and the fault matrix in lockstep, judged by the ground truth.

    Every finished trial is cached (keyed by its row, preset, seed and the code's version): an
    interrupted run resumes where it stopped. Prints and writes the tables.

    \b
    offboard-lander bench --rows paper --seeds 20
    offboard-lander bench --rows faults --faults none,gust,camera_freeze --seeds 10
    offboard-lander bench --engine ray --address auto --seeds 200
    """
    from .bench.cache import TrialCache
    from .bench.engines import open_engine
    from .bench.jobs import FAULT_KINDS, select_jobs
    from .bench.run import run_bench
    from .errors import SweepError

    try:
        speed_list = _speeds(speeds)
    except click.BadParameter as err:
        _fail(f"--speeds: {err.message}")
    if speed_list is None:
        _fail("--speeds: give the UGV's speeds in m/s")
    if out_path.suffix != ".json":
        _fail(f"--out {out_path}: a .json file")
    cache_path = cache_path or out_path.with_suffix(".cache.jsonl")
    if cache_path.resolve() in (out_path.resolve(), out_path.with_suffix(".md").resolve()):
        _fail(f"--cache {cache_path}: the result's own file; give another")
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        _fail(f"--out {out_path}: {err}")
    try:
        jobs = select_jobs(rows, presets, seeds, first_seed, fault_kinds or ",".join(FAULT_KINDS), speed_list)
        with (
            _sigterm_as_ctrl_c(),
            TrialCache(cache_path) as cache,
            open_engine(engine_name, address, workers) as engine,
        ):
            run = run_bench(jobs, engine, cache, out_path, click.echo)
    except SweepError as err:
        _fail(str(err))
    except KeyboardInterrupt:
        run = None
    if run is None or run.interrupted:
        _fail("interrupted: the finished trials are cached; the same command resumes", EXIT_INTERRUPTED)


@main.command()
@click.argument("log_path", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_path", type=click.Path(dir_okay=False, path_type=Path),
              help="The PNG to write (default: beside the input, .png).")  # fmt: skip
@click.option("--bench", "bench_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Plot a landing benchmark result (offboard-lander bench) instead.")  # fmt: skip
def plot(log_path, out_path, bench_path) -> None:
    """Plot a flight log, or a landing benchmark's result.

    A flight log (from `fly`, `demo` or `trial` --log): positions and phases, the estimate, the
    error, the commands.

    \b
    offboard-lander plot flight.csv -o flight.png
    offboard-lander plot --bench out/bench.json
    """
    if (log_path is None) == (bench_path is None):
        _fail("give a flight log, or --bench RESULT.json")
    source = bench_path or log_path
    if not source.is_file():
        _fail(f"{source}: no such file")
    out = out_path or source.with_suffix(".png")
    if not out.parent.is_dir():
        _fail(f"--out: folder {out.parent} does not exist")
    from .flightlog import FlightLogError
    from .plot import plot_bench, plot_flight

    try:
        plot_bench(source, out) if bench_path else plot_flight(source, out)
    except FlightLogError as err:
        _fail(str(err))
    except (KeyError, ValueError) as err:  # json/number parsing of a file that is not what it claims
        _fail(f"{source}: not a {'benchmark result' if bench_path else 'flight log'} ({err})")
    click.echo(f"wrote {out}")


if __name__ == "__main__":
    main()
