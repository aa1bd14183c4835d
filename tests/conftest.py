"""Shared fixtures: the paper scenario, simulated once per test session; a session cache."""

from dataclasses import replace

import pytest

from varigain import scenario
from varigain.sim.simulate import simulate


@pytest.fixture(scope="session", autouse=True)
def design_cache(tmp_path_factory):
    """Designs of a_max = "auto" are cached in a folder of this session, not the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VARIGAIN_DESIGN_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="session")
def paper():
    """The paper's own two controllers (the scenario's designed one has its own tests)."""
    doc, _ = scenario.load_document("paper")
    return scenario.build(doc, only=["constant", "variable"])


@pytest.fixture(scope="session")
def paper_runs(paper):
    return {
        c.name: simulate(paper.plant, c, paper.trajectory, paper.q0, paper.settings)
        for c in paper.controllers
    }


@pytest.fixture(scope="session")
def exact_plant(paper):
    """The model exact: no friction, ideal drives (Proposition 1's setting)."""
    friction = replace(paper.plant.friction, coulomb_scale=0.0, viscous_scale=0.0)
    return replace(paper.plant, friction=friction, drive_limits=False)
