"""Real PX4 SITL (SIH) for tests: started and stopped by its own pid through its `px4-sitl` script.

The script is found through the PX4_SITL environment variable (.ci/run sets it); where it is not
set, beside this repository's folder in ``shared/px4-sitl/px4-sitl``. Without it the PX4 tests skip,
except under CI, where they fail: CI must run them.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
SCRIPT = Path(os.environ.get("PX4_SITL", ROOT.parent / "shared" / "px4-sitl" / "px4-sitl"))


@dataclass(frozen=True)
class Px4:
    pid: int
    instance: int
    url: str  # MAVSDK's: udpin://127.0.0.1:14540+N
    sysid: int
    gcs_port: int  # PX4's GCS link listens here (18570+N)


def require_px4() -> None:
    if not SCRIPT.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"PX4 SITL not found at {SCRIPT} (set PX4_SITL)")
        pytest.skip(f"PX4 SITL not found at {SCRIPT} (set PX4_SITL)")


@contextlib.asynccontextmanager
async def px4_sitl() -> AsyncIterator[Px4]:
    require_px4()
    proc = await asyncio.create_subprocess_exec(
        str(SCRIPT), "start", stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    out, err = await asyncio.wait_for(proc.communicate(), 90)
    if proc.returncode != 0:
        pytest.fail(f"px4-sitl start failed: {err.decode()[-2000:]}")
    fields = dict(part.split("=", 1) for part in out.decode().strip().splitlines()[-1].split())
    px4 = Px4(
        int(fields["pid"]), int(fields["instance"]), fields["url"], int(fields["sysid"]),
        18570 + int(fields["instance"]),
    )  # fmt: skip
    try:
        yield px4
    finally:
        stop = await asyncio.create_subprocess_exec(str(SCRIPT), "stop", str(px4.pid))
        await asyncio.wait_for(stop.wait(), 30)
