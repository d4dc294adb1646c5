"""Exception types of the application, one per subsystem."""


class LanderError(Exception):
    """Base of the application's errors: says what failed and how to fix it."""


class LinkError(LanderError):
    """The vehicle link: connection, discovery, commands that were refused or timed out."""


class ModeNotSeen(LinkError):
    """The vehicle acknowledged a mode command, but its reports did not show the mode in time."""


class CommandRefused(LinkError):
    """The vehicle answered a command with a refusal (its result, and PX4's STATUSTEXT if any)."""


class ActionError(LanderError):
    """An action could not do its job (timed out, the vehicle misbehaved, the target was lost)."""


class VisionError(LanderError):
    """The camera and the marker pipeline: sources that fail, calibration files that are wrong."""


class FrameSourceError(VisionError):
    """A frame source could not deliver: it cannot be opened, it ended, or it stalled."""


class FrameStall(FrameSourceError):
    """No frame within the read's timeout: the source is still open and may deliver again."""


class FrameDecodeError(VisionError):
    """A frame arrived but could not be decoded; the source itself may go on."""


def first_error(group: BaseExceptionGroup) -> BaseException:
    """The first leaf of a (nested) exception group: the error a TaskGroup's failure is about."""
    err: BaseException = group
    while isinstance(err, BaseExceptionGroup):
        err = err.exceptions[0]
    return err


class TakenOver(LanderError):
    """Someone else (the pilot, a ground station, a PX4 failsafe) changed the vehicle's mode: the
    app sends that vehicle nothing more for the rest of the run."""


class PreflightError(LanderError):
    """PX4's parameters would make the mission end badly (preflight.py): nothing was armed."""


class SweepError(LanderError):
    """A sweep (`bench`, `tune`) cannot run: its engine, cluster, cache or study storage is not usable."""
