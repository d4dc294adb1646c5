"""Every wait has a timeout: wait on a telemetry stream for a condition, or fail saying what."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncGenerator, Callable
from typing import TypeVar

from ..errors import LinkError

T = TypeVar("T")


async def wait_for(
    stream: AsyncGenerator[T, None], done: Callable[[T], bool], timeout_s: float, what: str
) -> T:
    """Consume ``stream`` until ``done(value)``; LinkError after ``timeout_s``. The stream is closed."""
    last = None
    try:
        async with asyncio.timeout(timeout_s):
            async for value in stream:
                last = value
                if done(value):
                    return value
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.0f} s waiting for {what} (last seen: {last})") from None
    finally:
        with contextlib.suppress(Exception):
            await stream.aclose()
    raise LinkError(f"telemetry ended while waiting for {what}")


async def poll_until(read: Callable, done: Callable, timeout_s: float, what: str, period_s: float = 0.1):
    """Poll a cached getter (``await telemetry.flight_mode()``) until ``done(value)``."""
    value = None
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                value = await read()
                if done(value):
                    return value
                await asyncio.sleep(period_s)
    except TimeoutError:
        raise LinkError(
            f"timed out after {timeout_s:.0f} s waiting for {what} (last seen: {value})"
        ) from None
