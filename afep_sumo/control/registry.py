"""The controllers, registered in one place: ``--controller`` words, runs, batches and the CLI
all read :data:`CONTROLLERS`."""

from __future__ import annotations

from typing import Any

from afep_sumo.control.afep import AfepController
from afep_sumo.control.controller import Controller, SumoController
from afep_sumo.core.params import PlannerParams

#: Every controller by its name, in the order the CLI lists them (the first is the default).
CONTROLLERS: dict[str, type[Controller]] = {c.name: c for c in (AfepController, SumoController)}

#: The names, as the CLI's choices.
CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLERS)


def controller_class(name: str) -> type[Controller]:
    """The registered controller ``name``; ValueError naming the known ones otherwise."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r} (known: "
                         f"{', '.join(CONTROLLER_NAMES)})") from None


def make_controller(name: str, params: PlannerParams, **kwargs: Any) -> Controller:
    """One controller ``name`` for one automated vehicle (``kwargs``: see
    :meth:`Controller.create`)."""
    return controller_class(name).create(params, **kwargs)
