"""A minimal async MAVLink ground station for protocol tests (pymavlink, MAVLink 2, sysid 255).

It listens on a loopback port the way MAVSDK's udpin does and answers the simulator at the
address the simulator sends from.
"""

from __future__ import annotations

import asyncio
import time

from pymavlink.dialects.v20 import common as mavlink


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, client: MavClient):
        self.client = client

    def datagram_received(self, data, addr):
        self.client.peer = addr
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.client.peers[msg.get_srcSystem()] = addr
                self.client.received.append((time.monotonic(), msg))
                self.client.new.set()


class MavClient:
    """``port``: listen there (where the vehicle sends). ``peer``: talk to this address first (PX4's
    GCS link, which answers whoever sends it a heartbeat) from a port of the system's choosing."""

    def __init__(self, port: int = 0, peer: tuple[str, int] | None = None):
        self.port = port
        self.fixed_peer = peer
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.received: list[tuple[float, object]] = []
        self.new = asyncio.Event()
        self.peer = None  # whoever sent last
        self.peers: dict[int, tuple] = {}  # by system id: where each vehicle sends from
        self.transport = None

    async def __aenter__(self) -> MavClient:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), local_addr=("127.0.0.1", self.port)
        )
        self._beat = asyncio.create_task(self._heartbeats()) if self.fixed_peer else None
        await self.wait("HEARTBEAT", timeout_s=10)
        return self

    async def _heartbeats(self) -> None:
        while True:
            hb = self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.transport.sendto(hb.pack(self.mav), self.fixed_peer)
            await asyncio.sleep(1.0)

    async def __aexit__(self, *exc):
        if self._beat is not None:
            self._beat.cancel()
        self.transport.close()

    def send(self, msg) -> None:
        self.transport.sendto(msg.pack(self.mav), self.peer)

    def send_raw(self, data: bytes) -> None:
        self.transport.sendto(data, self.peer)

    def command(self, command: int, *params: float, target: int = 1) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = self.mav.command_long_encode(target, 1, command, 0, *p)
        self.transport.sendto(msg.pack(self.mav), self.fixed_peer or self.peers.get(target, self.peer))

    async def wait(self, kind: str, cond=lambda m: True, timeout_s: float = 5.0, since: float = 0.0):
        """The first message of ``kind`` received after ``since`` (monotonic) matching ``cond``."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            for t, msg in self.received[seen:]:
                if t >= since and msg.get_type() == kind and cond(msg):
                    return msg
            seen = len(self.received)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no {kind} matching the condition within {timeout_s} s")
            self.new.clear()
            try:
                async with asyncio.timeout(remaining):
                    await self.new.wait()
            except TimeoutError:
                pass

    async def ack(self, command: int, timeout_s: float = 3.0, since: float = 0.0):
        return await self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s, since)

    def statustexts(self, since: float = 0.0) -> list[str]:
        return [m.text for t, m in self.received if t >= since and m.get_type() == "STATUSTEXT"]

    def count(self, kind: str, since: float, until: float | None = None) -> int:
        until = until or time.monotonic()
        return sum(1 for t, m in self.received if since <= t <= until and m.get_type() == kind)
