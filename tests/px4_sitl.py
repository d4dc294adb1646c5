"""Real PX4 SITL (SIH) for tests: started and stopped by its own pid through its `px4-sitl` script.

The script is named by the PX4_SITL environment variable (.ci/run sets it): `px4-sitl start
[--instance N]` prints PX4's pid and MAVSDK URL, `px4-sitl stop PID` stops it (docs/px4_sitl.md).
Without it the PX4 tests skip, except under CI, where they fail: CI must run them.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from offboard_lander.sim_process import start_px4_sitl

SCRIPT = Path(os.environ.get("PX4_SITL", ""))


@dataclass(frozen=True)
class Px4:
    pid: int
    instance: int
    url: str  # MAVSDK's: udpin://127.0.0.1:14540+N
    sysid: int
    gcs_port: int  # PX4's GCS link listens here (18570+N)
    log: Path  # PX4's console log

    def failed_safe(self, fly_output: str = "") -> bool:
        """PX4 failed safe for a reason of its own, nothing the app did: SIH's sensors timed out (on
        a loaded machine: "No valid data from Baro 0") before its first failsafe, or the failsafe
        took the UAV out of a mode of PX4's own (fly says "went from TAKEOFF to POSCTL": a mode that
        could not run, its estimate lost). An offboard loss, the app's doing, is neither."""
        text = self.log.read_text(errors="replace")
        first = text.find("Failsafe activated")
        if first < 0:
            return False
        was = re.search(r"went from (\S+) to", fly_output)
        return "No valid data from" in text[:first] or (was is not None and was.group(1) != "OFFBOARD")


def require_px4() -> None:
    if not SCRIPT.is_file():
        why = f"PX4 SITL not found at {SCRIPT}" if SCRIPT.name else "PX4_SITL is not set"
        if os.environ.get("CI"):
            pytest.fail(f"{why}: CI runs the PX4 SITL tests")
        pytest.skip(f"{why} (PX4_SITL: the px4-sitl launcher)")


@contextlib.asynccontextmanager
async def px4_sitl(first_instance: int = 1) -> AsyncIterator[Px4]:
    """A PX4 on the first free instance from ``first_instance`` (its system id: instance + 1)."""
    require_px4()
    instances = None if first_instance == 1 else range(first_instance, 31)  # None: the launcher's choice
    rc, out, err = await start_px4_sitl(str(SCRIPT), instances)
    if rc != 0:
        pytest.fail(f"px4-sitl start failed: {err[-2000:]}")
    fields = dict(part.split("=", 1) for part in out.strip().splitlines()[-1].split())
    px4 = Px4(
        int(fields["pid"]), int(fields["instance"]), fields["url"], int(fields["sysid"]),
        18570 + int(fields["instance"]), Path(fields["log"]),
    )  # fmt: skip
    try:
        yield px4
    finally:
        stop = await asyncio.create_subprocess_exec(str(SCRIPT), "stop", str(px4.pid))
        await asyncio.wait_for(stop.wait(), 30)
