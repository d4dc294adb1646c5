"""The real-time simulator: the world paced to the wall clock, each vehicle a PX4 on its own UDP port.

Like PX4 SITL, each vehicle sends from its own socket to the port a client listens on (14540 for
the UAV, 14541 for the UGV) and answers whoever talks to it there. Every socket binds to loopback
unless asked otherwise. Pacing runs on absolute deadlines: when late it skips (the simulation
slows down), it never bursts.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import socket
import statistics
import struct
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from ..camera.stream import MjpegServer, encode_jpeg
from ..world import World
from .endpoint import VehicleEndpoint
from .telemetry import MAV_TYPE_GROUND_ROVER, MAV_TYPE_QUADROTOR, TelemetryEncoder, unix_now_s

log = logging.getLogger(__name__)

MAX_LAG_S = 0.25  # behind the wall clock by more than this: drop the lag instead of catching up


@dataclass(frozen=True, slots=True)
class Ports:
    uav: int = 14540
    ugv: int = 14541
    gcs: int | None = None  # QGroundControl listens on 14550
    camera: int | None = 8090  # the camera's MJPEG stream (HTTP); None: no camera
    host: str = "127.0.0.1"
    bind_host: str = "127.0.0.1"


def stream_stats(arrivals_s: list[float]) -> dict:
    """Rate and period percentiles of a stream of arrival times (host monotonic clock, s)."""
    periods_ms = sorted((b - a) * 1000 for a, b in itertools.pairwise(arrivals_s))
    return {
        "count": len(arrivals_s),
        "rate_hz": round((len(arrivals_s) - 1) / (arrivals_s[-1] - arrivals_s[0]), 2),
        "period_p50_ms": round(statistics.median(periods_ms), 3),
        "period_p99_ms": round(periods_ms[int(0.99 * (len(periods_ms) - 1))], 3),
        "period_max_ms": round(periods_ms[-1], 3),
    }


SO_TIMESTAMPNS = 35  # Linux (asm-generic/socket.h); Python's socket module does not name it


def _kernel_stamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram on arrival (Linux); False where it cannot."""
    if sys.platform != "linux":
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


class _Link:
    """One vehicle's UDP socket. Each datagram is stamped by the kernel when it arrives, so the
    setpoint stream's timing is the sender's, not the moment this loop got round to reading it."""

    def __init__(self, name: str, endpoint: VehicleEndpoint, world: World, bind_host: str):
        self.name = name  # the vehicle's, for its packet_loss faults
        self.endpoint = endpoint
        self.world = world
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((bind_host, 0))
        self.kernel_stamps = _kernel_stamps(self.sock)
        asyncio.get_running_loop().add_reader(self.sock.fileno(), self._readable)

    def _readable(self) -> None:
        while True:
            try:
                data, ancillary, _, addr = self.sock.recvmsg(65535, 64)
            except BlockingIOError:
                return
            except OSError:  # e.g. ICMP port unreachable while no client listens
                self.endpoint.stats.counters["socket_errors"] += 1
                return  # the socket stays readable if more is queued
            read = time.monotonic()
            if self._lost() or self.world.faults.deaf(self.name, self.world.time_s):
                continue
            arrived = read
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= 16:
                    sec, nsec = struct.unpack("qq", payload[:16])  # CLOCK_REALTIME
                    arrived = read - (time.time() - (sec + nsec * 1e-9))
            replies = self.endpoint.receive(data, self.world.time_s, min(arrived, read), read)
            if self.endpoint.silent(self.world.time_s):
                continue  # a lost link: it hears and acts, but says nothing, acks included
            for reply in replies:
                self.sendto(reply, addr)

    def _lost(self) -> bool:
        """A packet_loss fault loses this datagram (either way)."""
        if self.world.faults.packet_lost(self.name, self.world.time_s):
            self.endpoint.stats.counters["packets_lost"] += 1
            return True
        return False

    def sendto(self, data: bytes, addr) -> None:
        if self._lost():
            return
        try:
            self.sock.sendto(data, addr)
        except OSError:  # a full buffer or nobody listening: UDP drops it, as the network would
            self.endpoint.stats.counters["socket_errors"] += 1

    def close(self) -> None:
        asyncio.get_running_loop().remove_reader(self.sock.fileno())
        self.sock.close()


class SimServer:
    def __init__(self, world: World, ports: Ports = Ports(), record_setpoints: bool = False):
        self.world = world
        self.ports = ports
        boot = unix_now_s()
        rates = world.config.telemetry.rates()
        vehicles = {"ugv": (world.ugv, MAV_TYPE_GROUND_ROVER)}
        if world.external_uav is None:  # a real PX4 speaks for itself
            vehicles["uav"] = (world.uav, MAV_TYPE_QUADROTOR)
        self.endpoints = {
            name: VehicleEndpoint(
                TelemetryEncoder(
                    model, int(model.params["MAV_SYS_ID"]), mav_type, world.home, model.origin_ned_m, boot
                ),
                rates,
                record_setpoints,
                silent=lambda t_s, name=name: bool(world.faults.active("link_loss", t_s, name)),
            )
            for name, (model, mav_type) in vehicles.items()
        }
        self._links: dict[str, list[tuple[_Link, tuple]]] = {}
        self.camera_stream = MjpegServer(ports.bind_host, ports.camera) if ports.camera is not None else None
        self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jpeg")
        self.overruns = 0
        self.stale_truth_frames = 0  # external UAV: frames not taken, its ground truth too old
        self.cpu_s = 0.0
        self.wall_s = 0.0
        # the monotonic time (CLOCK_MONOTONIC, the same in every process) at world time 0, as the
        # run first anchored it (after an overrun the world runs behind it): what a client's receipt
        # times are measured on, while ``overruns`` is 0
        self.t0_monotonic_s: float | None = None
        self.ready = asyncio.Event()

    async def _open(self) -> None:
        p = self.ports
        if self.camera_stream is not None:
            _ = self.world.camera  # build the scene now, not on the first tick of the paced loop
            await self.camera_stream.start()
        for name, port in (("uav", p.uav), ("ugv", p.ugv)):
            if name not in self.endpoints:
                continue
            targets = [(p.host, port)] + ([(p.host, p.gcs)] if p.gcs else [])
            self._links[name] = []
            for target in targets:
                self._links[name].append((_Link(name, self.endpoints[name], self.world, p.bind_host), target))

    async def _close(self) -> None:
        self._encoder.shutdown(wait=False, cancel_futures=True)
        for links in self._links.values():
            for link, _ in links:
                link.close()
        if self.camera_stream is not None:
            await self.camera_stream.close()

    def _camera_tick(self) -> None:
        """Capture when a frame is due and someone watches; publish it after the capture latency.

        The world is snapshotted at its tick; the rendering and the JPEG encoding (a few ms) run in
        a worker thread, so that the loop keeps receiving (and stamping) the vehicles' messages on
        time."""
        world, stream = self.world, self.camera_stream
        if stream is None or not world.camera.due(world.time_s) or not stream.has_clients:
            return
        if world.external_uav is not None and not world.external_uav.truth_fresh:
            self.stale_truth_frames += 1  # no frame of a UAV frozen in time
            return
        frame, render = world.camera.snapshot()
        captured_monotonic = time.monotonic()
        loop = asyncio.get_running_loop()
        quality = world.config.camera.jpeg_quality
        publish_at = loop.time() + frame.latency_s
        stamp = frame.capture_time_s if world.config.camera.stamps_capture_time else None
        encoding = loop.run_in_executor(self._encoder, lambda: encode_jpeg(render(), quality))

        def publish(done: asyncio.Future) -> None:
            jpeg = done.result()
            if jpeg is not None:
                args = (jpeg, stamp, frame.seq, captured_monotonic)
                loop.call_at(max(publish_at, loop.time()), stream.publish, *args)

        encoding.add_done_callback(publish)

    def _send_due(self) -> None:
        t = self.world.time_s
        for name, ep in self.endpoints.items():
            out = ep.due(t)
            if not out:
                continue
            for link, target in self._links[name]:
                for data in out:
                    link.sendto(data, target)

    async def run(self, duration_s: float | None = None, stop: asyncio.Event | None = None) -> None:
        """Run in real time until ``duration_s`` of simulation time has passed or ``stop`` is set."""
        await self._open()
        world = self.world
        loop = asyncio.get_running_loop()
        cpu0, wall0 = time.process_time(), loop.time()
        anchor_wall, anchor_tick = loop.time(), world.tick
        self.t0_monotonic_s = anchor_wall - anchor_tick / world.physics_hz  # loop.time() is monotonic
        self.ready.set()
        try:
            while (duration_s is None or world.time_s < duration_s) and not (stop and stop.is_set()):
                target = anchor_tick + int((loop.time() - anchor_wall) * world.physics_hz)
                if target - world.tick > MAX_LAG_S * world.physics_hz:
                    self.overruns += 1
                    anchor_wall, anchor_tick = loop.time(), world.tick
                    target = world.tick + world.control_divider
                while world.tick < target:
                    world.step()
                    if world.tick % world.control_divider == 0:
                        self._send_due()
                        self._camera_tick()
                next_tick = (world.tick // world.control_divider + 1) * world.control_divider
                deadline = anchor_wall + (next_tick - anchor_tick) / world.physics_hz
                await asyncio.sleep(max(deadline - loop.time(), 0.0))
        finally:
            self.cpu_s = time.process_time() - cpu0
            self.wall_s = loop.time() - wall0
            await self._close()
        log.info("simulator stopped at t=%.2f s", world.time_s)

    def report(self) -> dict:
        rep = self.world.recorder.report()
        links = {}
        for name, ep in self.endpoints.items():
            info = {
                "counters": dict(sorted(ep.stats.counters.items())),
                "commands": [[round(t, 3), what, sysid] for t, what, sysid in ep.stats.command_log],
                "last_setpoint_s": ep.stats.last_setpoint_s,
            }
            rx, read = ep.stats.setpoint_rx_s, ep.stats.setpoint_read_s
            if len(rx) > 2:
                stamps = all(link.kernel_stamps for link, _ in self._links.get(name, []))
                info["setpoint_arrival_stamps"] = "kernel" if stamps else "loop"
                info["setpoint_stream"] = stream_stats(rx)  # as it arrived
                info["setpoint_stream_read"] = stream_stats(read)  # as the simulator's loop read it
                info["setpoint_rx_monotonic_s"] = [round(t, 6) for t in rx]
                info["setpoint_read_monotonic_s"] = [round(t, 6) for t in read]
            links[name] = info
        rep["links"] = links
        if self.camera_stream is not None:
            rep["camera"] = {"url": self.camera_stream.url, "frames_sent": self.camera_stream.frames_sent}
        rep["realtime"] = {
            "wall_s": round(self.wall_s, 3),
            "cpu_s": round(self.cpu_s, 3),
            "cpu_percent": round(100 * self.cpu_s / self.wall_s, 1) if self.wall_s else None,
            "overruns": self.overruns,
            "t0_monotonic_s": self.t0_monotonic_s,
            "stale_truth_frames": self.stale_truth_frames,
        }
        return rep

    def write_report(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.report(), indent=2) + "\n")
