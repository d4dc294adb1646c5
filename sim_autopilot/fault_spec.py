"""The world file's `faults:` section: what goes wrong, and when (sim_autopilot/faults.py makes it happen).

Every fault fires once, when its trigger (``when``) first holds: ``at_s`` (simulation time since
boot), ``after_liftoff_s`` (after the UAV's first liftoff) or ``below_height_m`` (the UAV's true
height above the deck, while it is within ``within_m`` of the marker horizontally, coming down to
it: once the UAV has been higher since its liftoff, not while it rests on the deck or climbs
away). A fault with a ``duration_s`` lasts that long; the others (a brake, a frame jump, a
takeover) are one event.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]
Metres = Annotated[float, Field(ge=-1000, le=1000, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class When(_Strict):
    """Exactly one trigger."""

    at_s: NonNegFloat | None = None
    after_liftoff_s: NonNegFloat | None = None
    below_height_m: PositiveFloat | None = None
    within_m: PositiveFloat = 3.0  # below_height_m counts only this close to the marker (horizontally)

    @model_validator(mode="after")
    def _one_trigger(self) -> When:
        given = [k for k in ("at_s", "after_liftoff_s", "below_height_m") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                f"give exactly one of at_s, after_liftoff_s, below_height_m (given: {given or 'none'})"
            )
        return self


class _Timed(_Strict):
    when: When
    duration_s: PositiveFloat


class CameraFreeze(_Timed):
    """The same image again and again, with fresh timestamps (a stuck driver)."""

    type: Literal["camera_freeze"]


class CameraBlack(_Timed):
    """Black frames (a covered lens, a failed exposure)."""

    type: Literal["camera_black"]


class CameraDrop(_Timed):
    """No frames at all (a dropped stream)."""

    type: Literal["camera_drop"]


class Occlusion(_Timed):
    """Part of the marker covered: this share of its width, from its left edge in the image."""

    type: Literal["occlusion"]
    fraction: Fraction


class FalseMarker(_Strict):
    """A second marker on the ground, all flight long: the landing tag's id (or another), its own
    size, at (north, east) metres from home (the world frame's origin), flat, in a white border as
    the deck's marker (of the deck's dictionary, without a nested marker). No trigger: it is there
    from the start."""

    type: Literal["false_marker"]
    id: Annotated[int, Field(ge=0)] = 16
    size_m: Annotated[float, Field(gt=0.02, le=5, allow_inf_nan=False)] = 0.4
    north_m: Metres = 0.0
    east_m: Metres = 0.0


class GpsJump(_Timed):
    """The target's reported position is off by this much (a GPS multipath jump), then back."""

    type: Literal["gps_jump"]
    target: Literal["uav", "ugv"]
    north_m: Metres = 0.0
    east_m: Metres = 0.0


class EkfReset(_Strict):
    """The target's local frame jumps by this much, for good (PX4's EKF resetting onto GPS)."""

    type: Literal["ekf_reset"]
    target: Literal["uav", "ugv"]
    when: When
    north_m: Metres = 0.0
    east_m: Metres = 0.0


class UgvBrake(_Strict):
    """The UGV brakes to a standstill at this deceleration, and stays stopped."""

    type: Literal["ugv_brake"]
    when: When
    decel_m_s2: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)]


class UgvTurn(_Timed):
    """The UGV turns at this rate (on top of its script) for a while."""

    type: Literal["ugv_turn"]
    rate_deg_s: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)]


class Gust(_Timed):
    """A gust on top of the wind (horizontal, m/s)."""

    type: Literal["gust"]
    north_m_s: Annotated[float, Field(ge=-30, le=30, allow_inf_nan=False)] = 0.0
    east_m_s: Annotated[float, Field(ge=-30, le=30, allow_inf_nan=False)] = 0.0


class LinkLoss(_Timed):
    """The target's telemetry stops for a while: it sends nothing, acknowledgements included (it
    still hears, and flies on); ``both_ways``: it hears nothing either (no setpoint, no command
    arrives: PX4's offboard-loss failsafe acts after COM_OF_LOSS_T)."""

    type: Literal["link_loss"]
    target: Literal["uav", "ugv"]
    both_ways: bool = False


class PacketLoss(_Timed):
    """This share of the target's MAVLink packets lost, each way, each packet on its own draw."""

    type: Literal["packet_loss"]
    target: Literal["uav", "ugv"]
    fraction: Fraction


class BatteryCritical(_Strict):
    """The UAV's battery at PX4's critical level from then on: PX4's battery failsafe acts
    (COM_LOW_BAT_ACT, after COM_FAIL_ACT_T of Hold)."""

    type: Literal["battery_critical"]
    when: When


class PilotTakeover(_Strict):
    """A ground station switches the UAV to this mode (PX4's DO_SET_MODE). Only the auto modes: PX4
    without RC refuses the manual ones, and a pilot on the sticks is not emulated."""

    type: Literal["pilot_takeover"]
    when: When
    mode: Literal["AUTO.LOITER", "AUTO.LAND", "AUTO.RTL"]


Fault = Annotated[
    FalseMarker
    | CameraFreeze
    | CameraBlack
    | CameraDrop
    | Occlusion
    | GpsJump
    | EkfReset
    | LinkLoss
    | PacketLoss
    | UgvBrake
    | UgvTurn
    | Gust
    | BatteryCritical
    | PilotTakeover,
    Field(discriminator="type"),
]


# the faults that act on the UAV's PX4 itself: the simulator's own PX4 only (with an external UAV,
# a real PX4, inject them with PX4's own tools: its failsafe parameters, `commander mode`, SIH's)
OWN_PX4_ONLY = ("pilot_takeover", "battery_critical", "gust")  # a gust: the simulator's own airframe
TARGETED = ("gps_jump", "ekf_reset", "link_loss", "packet_loss")


def on_the_uavs_px4(faults: list[Fault]) -> list[str]:
    """The faults in ``faults`` that act on the UAV's PX4 (its modes, battery, estimate, link, or
    the simulated airframe it flies)."""
    return [
        f.type
        for f in faults
        if f.type in OWN_PX4_ONLY or (f.type in TARGETED and getattr(f, "target", None) == "uav")
    ]
