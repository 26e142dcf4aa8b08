"""The link a config asks for: one link of ``[link] kind``, or, with ``[link] pose_link``,
a :class:`~rover_driver.links.split.SplitLink` of the pose source (``role = "pose"``) and
the link that takes the setpoints (``role = "wheels"``). ``run``, ``demo`` and
``link-check`` make it here."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from rover_driver.app.config import Config
from rover_driver.links.base import Link, LinkSetup, ReceiveMode, make_link
from rover_driver.links.split import SplitLink


def link_setup(
    config: Config,
    clock: Callable[[], float] = time.monotonic,
    receive: ReceiveMode = "thread",
) -> LinkSetup:
    """What every link of ``config`` gets besides its parameters: the clock, how it
    receives, and the vehicle's wheel limit and geometry."""
    vehicle = config.vehicle
    return LinkSetup(
        clock=clock,
        receive=receive,
        max_wheel_speed_radps=vehicle.max_wheel_speed_radps,
        wheel_radius_m=vehicle.wheel_radius_m,
        track_width_m=vehicle.track_width_m,
    )


def configured_link(config: Config, setup: LinkSetup) -> Link:
    """The link of ``config`` (not yet open)."""
    section = config.link
    if section.pose_params is None:
        return make_link(section.kind, section.params, setup)
    pose_setup = dataclasses.replace(setup, role="pose")
    wheels_setup = dataclasses.replace(setup, role="wheels")
    return SplitLink(
        make_link(section.pose_link, section.pose_params, pose_setup),
        make_link(section.kind, section.params, wheels_setup),
    )
