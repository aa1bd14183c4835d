"""The drives law's certified floor (varigain.design.floor): sound, and checked along its run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from varigain import scenario
from varigain.app import design_job
from varigain.control.room import room_at
from varigain.errors import ConfigError

#: The paper with a planned 3 s approach onto the path (the 0.3 m step's transient leaves the
#: waist no certified room) and a floor for 0.2 m/s^2 of disturbance estimate (the observer's
#: peak on the paper's run is about 0.12 m/s^2); short, and a coarse certificate.
PLANNED = ["trajectory.approach=3", "design.disturbance=0.2", "simulation.horizon=6",
           "metrics.steady_start=4", "design.tolerance=0.3"]  # fmt: skip


def _paper(*settings):
    doc, _ = scenario.load_document("paper")
    exp = scenario.build(scenario.apply_overrides(doc, list(settings)))
    return exp, design_job.pick(exp, "drives")


@pytest.fixture(scope="module")
def certified():
    exp, c = _paper(*PLANNED)
    f, check, res = design_job.run_floor(exp, c, lambda line: None)
    return exp, c, f, check, res


def test_a_planned_approach_has_a_positive_floor_that_its_run_keeps(certified):
    _, c, f, check, res = certified
    assert 0.0 < f.s_min <= f.sampled
    assert check["covered"] == 1.0 and not check["saturated"]
    assert check["room_at_least_s_min"] and check["kmax_at_least_floor"]
    # the run's own room and k_max, read from its records, against the floor
    assert (res.room[:, 0] >= f.s_min).all()
    assert (res.kmax >= f.kmax).all()
    # the floor is eq. (11) on the room: k + 2 sqrt(k) = s_min
    assert np.allclose(f.kmax + 2.0 * np.sqrt(f.kmax), f.s_min * c.room.shape)


def test_the_law_own_room_is_at_least_the_floor_at_random_states_of_the_certified_boxes(
    certified,
):
    """The certificate is sound for the law's own room function (not the design's bounds):
    random states of its boxes, with speeds, feed-forwards and forces at random points and
    at random vertices of what it assumes."""
    exp, c, f, _, _ = certified
    rng = np.random.default_rng(11)
    boxes, qd_max = f.certificate.boxes, f.certificate.qd_max
    n = boxes.shape[1]
    for k in rng.integers(0, len(boxes), 300):
        q = rng.uniform(boxes[k, :, 0], boxes[k, :, 1])
        pick = (lambda: rng.choice([-1.0, 1.0], n)) if k % 2 else (lambda: rng.uniform(-1, 1, n))
        qd, centre, force = pick() * qd_max[k], pick() * f.centre, pick() * f.spec.max_force
        s, _, _ = room_at(exp.robot, q, qd, centre, force, c.room.utilisation, c.room.shape)
        assert s >= f.s_min * (1 - 1e-9), (q, qd, centre, force, s)


def test_the_step_onto_the_path_has_no_certified_floor_and_says_why():
    exp, c = _paper("simulation.horizon=2", "metrics.steady_start=1")
    with pytest.raises(ConfigError, match=r"joint 1's drive cannot hold.*trajectory.approach"):
        design_job.run_floor(exp, c, lambda line: None)


def test_varigain_design_writes_the_floor_of_a_drives_law(tmp_path, capsys):
    from varigain.app.cli import main

    out = tmp_path / "floor"
    sets = [a for s in PLANNED for a in ("--set", s)]
    assert main(["design", "paper", "--controller", "drives", "--out", str(out), *sets]) == 0
    assert {p.name for p in out.iterdir()} >= {
        "design.json",
        "design.md",
        "room.png",
        "design.html",
        "replay.html",
    }
    d = json.loads((out / "design.json").read_text())
    assert d["law"] == "drives" and d["controller"] == "drives"
    assert d["room"]["certified_s_min_m_s2"] > 0 and d["check"]["room_at_least_s_min"] is True
    md = (out / "design.md").read_text()
    assert "room ≥ s_min wherever covered | **yes**" in md
    assert "from the law's own run" in md
    assert "certified room s_min" in capsys.readouterr().out
