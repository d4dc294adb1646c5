"""Online commands while flying, on a loopback-only TCP channel: one JSON object per line each way.

    {"command": "abort"}                       -> the UAV holds and lands; the run ends "aborted"
    {"command": "land"}                        -> emergency land, at once
    {"command": "pause"} / {"command": "resume"}
    {"command": "replace", "mission": "/abs/path/new.yaml"}
    {"command": "status"}

Every request gets one reply: {"ok": true, "reply": "..."} or {"ok": false, "error": "..."}. A
malformed request (not JSON, unknown command, bad mission file) is refused and changes nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from ..errors import LanderError
from .manager import MissionManager
from .schema import load_mission

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
MAX_LINE_BYTES = 65_536
DEFAULT_PORT = 14600


class CommandError(LanderError):
    """The command channel: it cannot listen, or a command cannot be sent or was refused."""


class CommandLine(BaseModel):
    """One line of the command channel: a command and its argument."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    command: Literal["abort", "land", "pause", "resume", "replace", "status"]
    mission: Path | None = None


def handle(manager: MissionManager, line: bytes) -> dict:
    """One request line -> its reply (pure but for what the command does to the manager)."""
    try:
        req = CommandLine.model_validate(json.loads(line))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {"ok": False, "error": "not a JSON object"}
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "request"
        return {"ok": False, "error": f"{where}: {e['msg']}"}
    try:
        if req.command == "status":
            return {"ok": True, "reply": manager.status()}
        if req.command == "replace":
            if req.mission is None:
                return {"ok": False, "error": "replace needs a mission file"}
            return {"ok": True, "reply": manager.command("replace", load_mission(req.mission))}
        return {"ok": True, "reply": manager.command(req.command)}
    except LanderError as err:
        return {"ok": False, "error": str(err)}


class CommandServer:
    def __init__(self, manager: MissionManager, port: int = DEFAULT_PORT):
        self.manager = manager
        self.port = port
        self._server: asyncio.Server | None = None

    async def __aenter__(self) -> CommandServer:
        try:
            self._server = await asyncio.start_server(self._serve, LOOPBACK, self.port, limit=MAX_LINE_BYTES)
        except OSError as err:
            raise CommandError(
                f"cannot listen for commands on {LOOPBACK}:{self.port}: {err.strerror}"
            ) from None
        self.port = self._server.sockets[0].getsockname()[1]
        log.info(
            "commands: offboard-lander command --port %d abort|land|pause|resume|replace|status", self.port
        )
        return self

    async def __aexit__(self, *exc) -> None:
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while line := await reader.readline():
                reply = handle(self.manager, line)
                log.info("command %s -> %s", line.strip()[:200], reply)
                writer.write(json.dumps(reply).encode() + b"\n")
                await writer.drain()
        except (ValueError, ConnectionError):  # a line over the limit, or the client went away
            with contextlib.suppress(ConnectionError):
                writer.write(json.dumps({"ok": False, "error": "request too long"}).encode() + b"\n")
        finally:
            writer.close()


async def send_command(port: int, request: dict, timeout_s: float = 5.0) -> dict:
    """Send one request to a running ``fly`` on this machine; its reply."""
    try:
        async with asyncio.timeout(timeout_s):
            reader, writer = await asyncio.open_connection(LOOPBACK, port)
            writer.write(json.dumps(request).encode() + b"\n")
            await writer.drain()
            line = await reader.readline()
            writer.close()
    except TimeoutError:
        raise CommandError(f"no reply from {LOOPBACK}:{port} within {timeout_s:.0f} s") from None
    except OSError as err:
        raise CommandError(f"nothing is flying on {LOOPBACK}:{port} ({err.strerror or err})") from None
    if not line:
        raise CommandError(f"{LOOPBACK}:{port} closed the connection without a reply")
    return json.loads(line)
