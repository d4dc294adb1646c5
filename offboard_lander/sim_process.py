"""Start `offboard-lander sim` as a child process and stop it by its own handle.

The application talks to the simulator only as it would to a real PX4: over MAVLink, from
another process. Used by `offboard-lander demo` and by the scenario tests.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import json
import os
import signal
import socket
import sys
import tempfile
import time
from collections.abc import AsyncIterator
from pathlib import Path

from .errors import LanderError

READY_LINE = "simulator ready"


def free_udp_port() -> int:
    """A UDP port on loopback that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.asynccontextmanager
async def machine_lock(name: str, poll_s: float = 0.1) -> AsyncIterator[None]:
    """``async with machine_lock("px4-sitl-start"):`` one holder at a time on this machine among
    this user's processes (an fcntl lock in the temporary folder; the wait can be cancelled). For
    what every process takes from the machine as a whole, such as PX4 SITL's instances and ports."""
    fd = os.open(
        Path(tempfile.gettempdir()) / f"offboard-lander-{name}-{os.getuid()}.lock", os.O_RDWR | os.O_CREAT
    )
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                await asyncio.sleep(poll_s)
        yield
    finally:
        os.close(fd)  # and with it the lock


async def start_px4_sitl(script: str, instances: range | None = None) -> tuple[int, str, str]:
    """``px4-sitl start`` (the launcher ``script``; docs/px4_sitl.md) on the first free instance of
    ``instances``, or on the launcher's own choice; its exit code, output and error output (the
    output's last line names the PX4: ``pid=... instance=... url=...``). One start at a time on
    this machine: the launcher picks an instance by its free ports, which the PX4 it starts binds
    seconds later."""
    rc, out, err = 1, "", f"no free instance in {instances}"
    async with machine_lock("px4-sitl-start"):
        for args in [()] if instances is None else [("--instance", str(i)) for i in instances]:
            proc = await asyncio.create_subprocess_exec(
                script, "start", *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
            )
            raw_out, raw_err = await asyncio.wait_for(proc.communicate(), 90)
            rc, out, err = proc.returncode, raw_out.decode(), raw_err.decode()
            if rc == 0 or not ("is taken" in err or "already running" in err):
                break
    return rc, out, err


async def watch_fly(
    fly: asyncio.subprocess.Process, timeout_s: float, mark: str
) -> tuple[list[str], float | None, bool]:
    """A `fly` child's output (stdout with stderr) until it ends: its lines, the monotonic time of
    the first line holding ``mark`` (None: none did), and whether it ended within ``timeout_s``
    (else it is killed, and a line saying so closes its output)."""
    lines: list[str] = []
    marked_at, ended = None, False
    try:
        async with asyncio.timeout(timeout_s):
            async for raw in fly.stdout:
                lines.append(raw.decode(errors="replace"))
                if marked_at is None and mark in lines[-1]:
                    marked_at = time.monotonic()
            await fly.wait()
            ended = True
    except TimeoutError:
        lines.append(f"fly not over within {timeout_s:.0f} s: stopped\n")
    finally:
        if fly.returncode is None:
            fly.kill()
            await fly.wait()
    return lines, marked_at, ended


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimProcess:
    """``async with SimProcess(uav_port=..., ugv_port=...) as sim: ...``; ``sim.report`` after exit;
    ``sim.calibration_path``: its camera's calibration (for a mission that names none)."""

    def __init__(
        self,
        uav_port: int,
        ugv_port: int,
        world: Path | None = None,
        extra: list[str] | None = None,
        ready_timeout_s: float = 30.0,
    ):
        self.uav_port, self.ugv_port = uav_port, ugv_port
        self.camera_port = free_tcp_port()
        self._dir = tempfile.TemporaryDirectory(prefix="offboard-lander-sim-")
        self.report_path = Path(self._dir.name) / "report.json"
        self.calibration_path = Path(self._dir.name) / "camera.yaml"
        ports = [
            "--uav-port",
            str(uav_port),
            "--ugv-port",
            str(ugv_port),
            "--camera-port",
            str(self.camera_port),
        ]
        self.args = [*ports, "--report", str(self.report_path)]
        self.args += ["--calibration-out", str(self.calibration_path)]
        if world is not None:
            self.args += ["--world", str(world)]
        self.args += extra or []
        self.ready_timeout_s = ready_timeout_s
        self.proc: asyncio.subprocess.Process | None = None
        self.report: dict | None = None
        self.stdout_lines: list[str] = []

    @property
    def uav_url(self) -> str:
        return f"udpin://127.0.0.1:{self.uav_port}"

    @property
    def ugv_url(self) -> str:
        return f"udpin://127.0.0.1:{self.ugv_port}"

    @property
    def camera_url(self) -> str:
        return f"http://127.0.0.1:{self.camera_port}/camera.mjpg"

    async def start(self) -> None:
        self.proc = await asyncio.create_subprocess_exec(  # -P: this interpreter's package, not the folder's
            sys.executable, "-P", "-m", "offboard_lander", "sim", *self.args,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        try:
            async with asyncio.timeout(self.ready_timeout_s):
                while True:
                    line = await self.proc.stdout.readline()
                    if not line:
                        err = (await self.proc.stderr.read()).decode(errors="replace").strip()
                        raise LanderError(f"the simulator exited before it was ready: {err}")
                    self.stdout_lines.append(line.decode().rstrip())
                    if self.stdout_lines[-1] == READY_LINE:
                        return
        except TimeoutError:
            await self.stop()
            raise LanderError(f"the simulator was not ready within {self.ready_timeout_s:.0f} s") from None

    async def stop(self, timeout_s: float = 15.0) -> int | None:
        """SIGINT (the simulator writes its report), then SIGKILL if it does not exit in time."""
        if self.proc is None:
            return None
        if self.proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGINT)
            try:
                async with asyncio.timeout(timeout_s):
                    await self.proc.wait()
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        if self.report_path.exists():
            self.report = json.loads(self.report_path.read_text())
        return self.proc.returncode

    async def __aenter__(self) -> SimProcess:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()
        self._dir.cleanup()
