"""Find MAVLink systems by id through MAVSDK 4 (several vehicles, several connections)."""

from __future__ import annotations

import asyncio
import logging
from urllib.parse import urlparse

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError

from ..errors import LinkError

log = logging.getLogger(__name__)

SCHEMES = {"udpin", "udpout", "udp", "tcpin", "tcpout", "tcp", "serial"}


def check_url(url: str) -> str:
    """Validate a MAVSDK connection URL before anything connects (LinkError names what is wrong)."""
    parsed = urlparse(url)
    if parsed.scheme not in SCHEMES:
        raise LinkError(f"connection URL {url!r}: scheme must be one of {', '.join(sorted(SCHEMES))}")
    if parsed.scheme != "serial":
        try:
            port = parsed.port
        except ValueError:
            port = None
        if port is None or not 0 < port < 65536:
            raise LinkError(f"connection URL {url!r}: needs a port, e.g. udpin://0.0.0.0:14540")
    return url


def ground_station() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


async def add_connections(mavsdk: Mavsdk, urls: list[str]) -> None:
    for url in urls:
        try:
            await mavsdk.add_any_connection(check_url(url))
        except MavsdkConnectionError as err:
            raise LinkError(f"cannot open {url}: {err}") from None


async def systems_by_id(mavsdk: Mavsdk, wanted: set[int], timeout_s: float) -> dict:
    """Wait until every system id in ``wanted`` has an autopilot; return them keyed by id."""

    async def found() -> dict:
        out = {}
        for s in await mavsdk.get_systems():
            if await s.has_autopilot():
                out[await s.get_system_id()] = s
        return out

    try:
        async with asyncio.timeout(timeout_s):
            have = await found()
            if wanted <= have.keys():
                return {k: have[k] for k in wanted}
            async for _ in mavsdk.on_new_system():
                have = await found()
                if wanted <= have.keys():
                    return {k: have[k] for k in wanted}
                # a system appears before its autopilot component is known: poll briefly
    except TimeoutError:
        pass
    have = await found()
    if wanted <= have.keys():
        return {k: have[k] for k in wanted}
    missing = ", ".join(str(i) for i in sorted(wanted - have.keys()))
    raise LinkError(
        f"no autopilot with system id {missing} within {timeout_s:.0f} s (found: {sorted(have) or 'none'})"
    )
