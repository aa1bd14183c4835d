"""Robots by name, for scenarios and the command line."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import lru_cache, partial

from varigain.errors import ConfigError
from varigain.robots.chain import SerialChain
from varigain.robots.planar2 import planar2
from varigain.robots.puma560 import puma560, puma560_6


@lru_cache(maxsize=8)
def _packaged(robot: str, tip: str) -> SerialChain:
    """A packaged URDF robot, parsed once per process.

    A chain is frozen, so it is safe to share; a sweep builds its scenario for every point.
    """
    from varigain.robots.urdf import load_urdf, packaged_urdf

    chain = load_urdf(packaged_urdf(robot), tip, name=robot)
    return replace(chain, description=_DESCRIPTIONS[robot])


#: Robots from the example-robot-data package's URDFs (the robots extra): name -> the link
#: whose origin is the tool point. The Franka Emika Panda to its hand's tool centre point (the
#: fingers held), the UR5 to its tool flange.
URDF_MODELS = {"panda": "panda_hand_tcp", "ur5": "tool0"}
_DESCRIPTIONS = {
    "panda": "Franka Emika Panda to its hand's tool centre point, fingers held (URDF of "
    "example-robot-data)",
    "ur5": "Universal Robots UR5 to its tool flange (URDF of example-robot-data)",
}
MODELS: dict[str, Callable[[], SerialChain]] = {
    "puma560": puma560,
    "puma560-6": puma560_6,
    "planar2": planar2,
    **{name: partial(_packaged, name, tip) for name, tip in URDF_MODELS.items()},
}


def model(name: str) -> SerialChain:
    """The registered robot called ``name``."""
    try:
        factory = MODELS[name]
    except KeyError:
        known = ", ".join(sorted(MODELS))
        raise ConfigError(f"unknown robot model {name!r}; expected one of: {known}") from None
    return factory()
