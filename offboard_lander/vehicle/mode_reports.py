"""Which mode a PX4 vehicle flies, from its two reports of it, and when that was heard.

PX4 reports its mode in the 1 Hz HEARTBEAT and in CURRENT_MODE; streamed at the 20 Hz the state node
asks for, CURRENT_MODE is sent whenever PX4's vehicle_status is published: at once on a change, and
at 2 Hz at least (src/modules/mavlink/streams/CURRENT_MODE.hpp; src/modules/commander/Commander.cpp).
The two arrive through separate subscriptions, in no guaranteed order between them: a heartbeat
sent during a Hold of a few milliseconds, between the app's own stop and restart of OFFBOARD, can
be read after the CURRENT_MODE that shows the OFFBOARD after it. So the mode has one source at a
time: CURRENT_MODE while one has been heard within ``CURRENT_MODE_FRESH_S``, the heartbeat
otherwise (a PX4 without CURRENT_MODE, or a link that lost several in a row).

CURRENT_MODE also says whether one of PX4's failsafes flies the vehicle: its mode is then not the
user's intended one (PX4's offboard-loss Hold: HOLD, intending OFFBOARD), which a mode alone does
not tell. A PX4 that does not say what it intends (0) leaves that to the heartbeat's
MAV_STATE_CRITICAL, out of OFFBOARD only: some PX4 versions raise it for a mere warning
(src/modules/commander/failsafe/framework.h, inFailsafe()).
"""

from __future__ import annotations

from .px4_mode import mode_name

CURRENT_MODE_FRESH_S = 2.0  # four of its periods at 2 Hz: three lost in a row keep it the source
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_CRITICAL = 5  # HEARTBEAT.system_status: armed, a failsafe active (or, on some PX4, a warning)


class ModeReports:
    """The vehicle's mode, folded from its HEARTBEATs and CURRENT_MODEs as they are heard."""

    def __init__(self) -> None:
        self.mode = "UNKNOWN"
        self.mode_t_s: float | None = None  # when the mode was last heard (local clock), None: never
        self.failsafe = False  # one of PX4's failsafes flies another mode than the intended one
        self.heartbeat: tuple[bool, str] | None = None  # the last HEARTBEAT's (armed, mode)
        self._current_mode_t_s: float | None = None
        self._intent_heard = False  # CURRENT_MODE says which mode the user intends

    def current_mode(self, t_s: float, custom_mode: int, intended_custom_mode: int) -> None:
        self.mode, self.mode_t_s, self._current_mode_t_s = mode_name(custom_mode), t_s, t_s
        self._intent_heard = intended_custom_mode != 0
        self.failsafe = intended_custom_mode not in (0, custom_mode)

    def heartbeat_heard(self, t_s: float, base_mode: int, custom_mode: int, system_status: int) -> None:
        mode = mode_name(custom_mode)
        self.heartbeat = (bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED), mode)
        if self._current_mode_t_s is None or t_s - self._current_mode_t_s > CURRENT_MODE_FRESH_S:
            self.mode, self.mode_t_s = mode, t_s
        if not self._intent_heard:
            self.failsafe = system_status == MAV_STATE_CRITICAL and mode != "OFFBOARD"
