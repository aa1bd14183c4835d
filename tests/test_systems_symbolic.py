"""The SymPy route (varigain.systems.symbolic) against the plain-function route: the same runs.

The pendulum of docs/systems.md as a Lagrangian, the shipped maglev as M, h and G: each run
through the same loop, law and plant as its plain-function twin, to 1e-12 over the run.
"""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sympy")

from varigain.app.cli import main  # noqa: E402 -- after the skip
from varigain.control.controller import Controller  # noqa: E402
from varigain.control.gains import saturating_gains  # noqa: E402
from varigain.control.impedance import Impedance  # noqa: E402
from varigain.errors import ModelError  # noqa: E402
from varigain.sim.settings import Settings  # noqa: E402
from varigain.sim.simulate import simulate  # noqa: E402
from varigain.systems import ActuatorLimits, System  # noqa: E402
from varigain.systems.shipped import maglev  # noqa: E402
from varigain.trajectories import hold, min_jerk  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "systems.md"

PENDULUM = """
    import sympy as sp


    def model():
        theta, omega = sp.symbols("theta omega")
        m, l, g, b = sp.symbols("m l g b", positive=True)
        L = m * l**2 * omega**2 / 2 + m * g * l * sp.cos(theta)  # T - V
        return {"q": [theta], "qd": [omega], "p": [m, l, g, b], "L": L,
                "h_extra": [b * omega], "y": [l * sp.sin(theta)]}
"""

MAGLEV = """
    import sympy as sp


    def model():
        z, zd = sp.symbols("z zd")
        m, g, k = sp.symbols("m g k", positive=True)
        return {"q": [z], "qd": [zd], "p": [m, g, k], "M": [[m]], "h": [-m * g],
                "G": [[-k / z**2]], "y": [z]}
"""


def _file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _law(kp, kmax):
    return Controller("tanh", saturating_gains([kp], [kmax]), Impedance([1.0], [10.0], [25.0]))


def test_the_lagrangian_pendulum_runs_as_the_plain_one_to_1e_12(tmp_path):
    plain_code = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)[0]
    fields = {"limits": ActuatorLimits.symmetric([8.0]), "joint_limits": [[-1.2, 1.2]]}
    params = [1.0, 0.5, 9.81, 0.05]
    plain = System.from_file(_file(tmp_path, "pendulum.py", plain_code), params, ["theta"],
                             ["x"], **fields)  # fmt: skip
    symbolic = System.from_sympy(_file(tmp_path, "pendulum_sym.py", PENDULUM), params,
                                 outputs=["x"], **fields)  # fmt: skip
    assert symbolic.coordinates == ("theta",)
    runs = [simulate(s.plant(), _law(100.0, 2.0), min_jerk([0.0], [0.3], 1.0), [0.0],
                     Settings(horizon=2.0)) for s in (plain, symbolic)]  # fmt: skip
    assert np.abs(runs[0].q - runs[1].q).max() <= 1e-12
    assert np.abs(runs[0].tau - runs[1].tau).max() <= 1e-12 * np.abs(runs[0].tau).max()


def test_the_sympy_maglev_runs_as_the_shipped_one_to_1e_12(tmp_path):
    shipped = maglev()
    symbolic = System.from_sympy(_file(tmp_path, "maglev_sym.py", MAGLEV), shipped.params,
                                 outputs=["z"], limits=shipped.limits,
                                 joint_limits=shipped.joint_limits, home=shipped.home)  # fmt: skip
    assert symbolic.functions.actuated
    runs = [simulate(s.plant(), _law(1.0e4, 5.0), hold([0.006]), [0.01], Settings(horizon=0.3))
            for s in (shipped, symbolic)]  # fmt: skip
    assert np.abs(runs[0].q - runs[1].q).max() <= 1e-12
    assert np.abs(runs[0].tau - runs[1].tau).max() <= 1e-12 * np.abs(runs[0].tau).max()


def test_a_sympy_model_runs_from_a_scenario(tmp_path):
    _file(tmp_path, "pendulum_sym.py", PENDULUM)
    from test_systems_cli import SCENARIO  # the user's pendulum scenario, by file

    toml = _file(
        tmp_path,
        "mine.toml",
        SCENARIO.replace('file = "pendulum.py"', 'sympy = "pendulum_sym.py"'),
    )
    out = tmp_path / "out"
    assert main(["run", str(toml), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["system"] == "pendulum_sym"
    assert "**holds**" in (out / "report.md").read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('"y": [l * sp.sin(theta)]', '"x": [l * sp.sin(theta)]'), "model() has no 'y'"),
        (('"L": L,', '"L": L, "G": [[1, 0]],'), "G must be 1 x 1"),
        (("L = m", "raise ValueError('no model'); L = m"), "failed as it was run: ValueError"),
        (('"L": L,', '"L": -L,'), "not positive definite"),
    ],
)  # fmt: skip
def test_bad_sympy_models_are_refused(tmp_path, edit, message):
    path = _file(tmp_path, "bad.py", PENDULUM.replace(*edit))
    with pytest.raises(ModelError, match=re.escape(message)):
        System.from_sympy(path, [1.0, 0.5, 9.81, 0.05])
