"""The flight controllers by name, as the command lines and tools offer them."""

from __future__ import annotations

from collections.abc import Callable

from flightstack.airframe import Airframe
from flightstack.controllers import Cascade
from flightstack.controllers.pd import pd_controller
from flightstack.controllers.pid import pid_controller
from flightstack.controllers.se3 import se3_controller
from flightstack.controllers.sliding_mode import asmc_controller, smc_controller

CONTROLLERS: dict[str, Callable[[Airframe], Cascade]] = {
    "asmc": asmc_controller,  # adaptive fuzzy sliding mode (the thesis's controller)
    "smc": smc_controller,  # classical sliding mode, fixed gain, sign switching
    "pid": pid_controller,  # PX4-style cascade with PX4's default gains
    "se3": se3_controller,  # geometric tracking control (Lee, Leok, McClamroch 2010)
    "pd": pd_controller,  # plain cascaded PD
}


def build_controller(name: str, airframe: Airframe) -> Cascade:
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r}: choose one of {', '.join(CONTROLLERS)}"
        ) from None
    return factory(airframe)
