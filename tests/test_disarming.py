"""The landing's disarm on the deck (actions/land_on_ugv.py, Disarming): PX4's commands only on the
ticks whose request holds, one in flight at most, none after the request lapses, a takeover out."""

from __future__ import annotations

import asyncio

import pytest

from offboard_lander.actions.land_on_ugv import DISARM_RETRY_S, Disarming
from offboard_lander.errors import CommandRefused, TakenOver
from offboard_lander.landing.core import Request


class Clock:
    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        return self.t


class Uav:
    """PX4 refusing the plain disarm (not landed yet); the forced one answered after ``answer_s``."""

    def __init__(self, clock: Clock, answer_s: float = 0.0, taken_over: bool = False):
        self.clock, self.answer_s, self.taken_over = clock, answer_s, taken_over
        self.sent: list[tuple[str, float]] = []
        self.finished: list[str] = []

    async def disarm(self):
        self.sent.append(("disarm", self.clock.now()))
        if self.taken_over:
            raise TakenOver("uav: disarm not sent: taken over (POSCTL)")
        try:
            await asyncio.sleep(self.answer_s)
        except asyncio.CancelledError:
            self.finished.append("disarm cancelled")
            raise
        raise CommandRefused("uav: disarm refused (DENIED): Disarming denied: not landed")

    async def force_disarm(self):
        self.sent.append(("force", self.clock.now()))
        try:
            await asyncio.sleep(self.answer_s)
        except asyncio.CancelledError:
            self.finished.append("force cancelled")
            raise
        self.finished.append("answered")


async def run(d: Disarming, clock: Clock, requests, dt: float = 0.01):
    for request in requests:
        d.tick(request)
        await asyncio.sleep(0)  # the command's task runs
        await asyncio.sleep(0)
        clock.t = round(clock.t + dt, 6)


async def test_a_held_disarm_is_asked_once_per_retry_and_a_refusal_only_asks_again():
    clock = Clock()
    uav = Uav(clock)
    d = Disarming(uav, clock)
    await run(d, clock, [Request.DISARM] * 250)  # 2.5 s
    assert [w for w, _ in uav.sent] == ["disarm"] * 3
    assert [t for _, t in uav.sent] == pytest.approx([0.0, DISARM_RETRY_S, 2 * DISARM_RETRY_S])
    await d.close()


async def test_nothing_is_sent_once_the_request_lapses_and_the_one_in_flight_is_cancelled():
    clock = Clock()
    uav = Uav(clock, answer_s=5.0)  # the forced disarm unanswered for a while
    d = Disarming(uav, clock)
    await run(d, clock, [Request.FORCE_DISARM] * 3 + [Request.NONE] * 300)
    assert uav.sent == [("force", 0.0)] and uav.finished == ["force cancelled"]  # and never sent again
    await d.close()


async def test_a_change_of_request_cancels_the_command_in_flight_and_a_forced_one_goes_at_once():
    clock = Clock()
    uav = Uav(clock, answer_s=5.0)  # neither answered for a while
    d = Disarming(uav, clock)
    await run(d, clock, [Request.DISARM] * 10 + [Request.FORCE_DISARM] * 10 + [Request.DISARM])
    assert [w for w, _ in uav.sent] == ["disarm", "force"]  # the plain one's retry waits its second
    assert uav.sent[1][1] == pytest.approx(0.1, abs=0.015)
    assert uav.finished == ["disarm cancelled", "force cancelled"]
    await d.close()


async def test_a_lapse_and_a_new_request_do_not_ask_sooner_than_the_retry():
    clock = Clock()
    uav = Uav(clock)
    d = Disarming(uav, clock)
    await run(d, clock, ([Request.DISARM] * 5 + [Request.NONE] * 5) * 15)  # flickering for 1.5 s
    assert [t for _, t in uav.sent] == pytest.approx([0.0, DISARM_RETRY_S])
    await d.close()


async def test_a_takeover_ends_the_landing():
    clock = Clock()
    d = Disarming(Uav(clock, taken_over=True), clock)
    with pytest.raises(TakenOver):
        await run(d, clock, [Request.DISARM] * 5)
    await d.close()
