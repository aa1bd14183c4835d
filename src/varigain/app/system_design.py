"""``varigain design`` for a system beyond arms: the largest k_max whose inputs stay in limits.

Sampled, not certified. An arm's design bounds its drives over a whole region by interval
arithmetic on its chain's kernel (:mod:`varigain.design`); a user's model is code varigain
cannot bound that way. So this design asks the question at states the system visits:

* the states: every ``STRIDE``-th sample of a run of the scenario with the controller, and
  ``PERTURBED`` states around each, q moved by up to ``margin`` of its region's width and the
  output's rate by up to ``speed_margin`` of the run's peak;
* at each, the input the law asks for is affine in the commanded acceleration a,
  u = G^-1 (M J^-1 (a - Jdot qd) + h), so its extreme over the box
  |a_r - xdd_o,r| <= k_max + 2 sqrt(k_p,r) min(v_0, |ed_r|) (eqs. 7-10: |K_p e| < k_max and
  |K_v ed| = 2 sqrt(k_p P) v_0 |sigma(ed / v_0)| <= 2 sqrt(k_p) min(v_0, |ed|), with
  v_0 = sqrt(k_max / k_p)), |xdd_o,r| <= xdd_0,r, is u_0 +- |W| b, W = G^-1 M J^-1, b that
  bound; ed is the state's own velocity error;
* k_max (one value for every output) fits when the states of its own run allow it (a faster
  law visits faster states); the largest that fits is bracketed and bisected, each step a run
  and its states (``BISECTIONS``);
* a last run with the designed k_max checks it: the inputs it delivered were never clipped.

What it covers is said in ``design.json`` and ``design.md``: the states sampled (how many,
from which runs), the margins, and the plant (the model itself).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from varigain import __version__
from varigain.control.gains import SATURATING, saturating_gains
from varigain.errors import ConfigError
from varigain.output import files, folders
from varigain.scenario.system import SystemExperiment
from varigain.sim.simulate import simulate

#: Every STRIDE-th sample of a run is a sampled state (at most BASE_STATES of them: every
#: (samples / BASE_STATES)-th of a longer run); PERTURBED states are drawn around each.
STRIDE, BASE_STATES, PERTURBED = 10, 500, 4
#: Geometric bisections of the bracket of k_max: each halves its logarithmic width.
BISECTIONS = 12


def designable(exp: SystemExperiment) -> list[str]:
    """The controllers whose k_max a design can find: saturating, not a drives law."""
    return [c.name for c in exp.controllers if c.gains.kind == SATURATING and c.room is None]


def design(exp: SystemExperiment, name: str, margin: float = 0.05,
           speed_margin: float = 0.2, progress: Any = print) -> dict[str, Any]:  # fmt: skip
    """The largest common k_max of controller ``name`` whose inputs stay within the limits.

    Args:
        exp: the system's scenario.
        name: a saturating controller of it.
        margin: the perturbation of q around each sampled state, as a fraction of the width of
            the model's region (of 1 where the region is unbounded).
        speed_margin: the perturbation of the output's rate, as a fraction of the run's peak.
        progress: where to say what it does.

    Raises:
        ConfigError: ``name`` is not a saturating controller of the scenario, or the limits
            leave no room even at k_max -> 0 (the reference's own acceleration is too much).
    """
    picked = [c for c in exp.controllers if c.name == name]
    fixed = designable(exp)
    if not picked or name not in fixed:
        raise ConfigError(f"--controller {name!r}: expected a saturating controller of the "
                          "scenario with a fixed k_max (a drives law's follows the room at "
                          f"each sample): {', '.join(fixed) or 'it has none'}")  # fmt: skip
    c = picked[0]
    kp, m = c.gains.kp, len(exp.system.outputs)
    lo, hi = exp.system.drives.lower, exp.system.drives.upper
    history: list[list[float]] = []
    sampled = {"states": 0}

    def own_states_fit(k: float) -> bool:
        """Whether k fits at the states of its own run (and their neighbours)."""
        res = simulate(exp.plant, replace(c, gains=saturating_gains(kp, np.full(m, k))),
                       exp.trajectory, exp.q0, exp.settings, qd0=exp.qd0)  # fmt: skip
        u0, W, ed = _affine_inputs(exp, res, margin, speed_margin, np.random.default_rng(0))
        sampled["states"] = u0.shape[0]
        found = _largest_kmax(u0, W, ed, kp, exp.xdd0, lo, hi)
        history.append([k, found])
        return found >= k

    # a k_max fits when the states of its own run allow it: a faster law visits faster states,
    # so the largest such k_max is bracketed and bisected (geometrically), each step a run
    good, bad = 0.0, float(np.min(c.gains.params[1]))
    while own_states_fit(bad):
        good, bad = bad, 4.0 * bad
        if bad > 1e12:
            break
    if good == 0.0:
        good = bad / 4.0
        while not own_states_fit(good):
            bad, good = good, good / 4.0
            if good < 1e-12:
                raise ConfigError("no k_max > 1e-12 keeps the inputs within their limits at the "
                                  "states of its own run")  # fmt: skip
    for _ in range(BISECTIONS):
        mid = float(np.sqrt(good * bad))
        good, bad = (mid, bad) if own_states_fit(mid) else (good, mid)
    kmax = good
    progress(f"  {len(history)} runs, each sampled at {sampled['states']} states: "
             f"k_max = {kmax:.6g}")  # fmt: skip
    states = sampled["states"]
    designed = replace(c, gains=saturating_gains(kp, np.full(m, kmax)))
    check = simulate(exp.plant, designed, exp.trajectory, exp.q0, exp.settings, qd0=exp.qd0)
    peak = np.abs(check.tau_cmd).max(axis=0)
    clipped = float(check.saturated.any(axis=1).mean())
    return {
        "controller": name,
        "k_max": [kmax] * m,
        "a_max": (exp.xdd0 + kmax + 2.0 * np.sqrt(kmax)).tolist(),
        "runs": history,  # [k_max run, the largest k_max its states allow]
        "states_sampled": states,
        "margin": margin,
        "speed_margin": speed_margin,
        "check": {
            "clipped_fraction": clipped,
            "peak_input_commanded": peak.tolist(),
            "holds": clipped == 0.0,
            "rms_error": np.sqrt(np.mean(check.error**2, axis=0)).tolist(),
        },  # fmt: skip
        "covers": (
            f"the inputs at {states} states: at most {BASE_STATES} samples of the scenario's "
            f"run with the last k_max and {PERTURBED} around each (q within {margin:g} "
            f"of its region's width, the output's rate within {speed_margin:g} of the "
            "run's peak), with every commanded acceleration the saturating law can "
            "give at each state's own velocity error; the plant is the model itself. "
            "Sampled, not certified: a state between the samples, or faster than the "
            "runs, may ask for more"
        ),
    }


def _affine_inputs(exp: SystemExperiment, res: Any, margin: float, speed_margin: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, ...]:  # fmt: skip
    """u_0 (K, n), W (K, n, m) and |ed| (K, m) at the sampled states: u = u_0 + W a."""
    system = exp.system
    n = system.dof
    lim = system.joint_limits
    width = np.where(np.isfinite(lim).all(axis=1), lim[:, 1] - lim[:, 0], 1.0)
    peak_rate = np.abs(res.qd).max(axis=0)
    task = system.default_task().data()
    u0s, Ws, eds = [], [], []
    stride = max(STRIDE, -(-res.t.shape[0] // BASE_STATES))
    for k in range(0, res.t.shape[0], stride):
        for j in range(PERTURBED + 1):
            q, qd = res.q[k].copy(), res.qd[k].copy()
            if j:
                q += margin * width * rng.uniform(-1, 1, n)
                qd += speed_margin * peak_rate * rng.uniform(-1, 1, n)
                q = np.clip(q, lim[:, 0], lim[:, 1])
            t = system.kernel_terms(task, q, qd)
            if not (np.all(np.isfinite(t.J)) and np.linalg.cond(t.J) < exp.settings.max_condition):
                continue
            Jinv = np.linalg.pinv(t.J)
            Ginv = np.linalg.inv(system.actuation(q))
            Ws.append(Ginv @ t.M @ Jinv)
            u0s.append(Ginv @ (t.c - t.M @ Jinv @ t.jdqd))
            eds.append(np.abs(res.xd_ref[k] - t.J @ qd))
    return np.array(u0s), np.array(Ws), np.array(eds)


def _largest_kmax(u0: np.ndarray, W: np.ndarray, ed: np.ndarray, kp: np.ndarray,
                  xdd0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:  # fmt: skip
    """The largest k >= 0 whose inputs' extremes u_0 +- |W| b stay within [lo, hi] everywhere.

    b = xdd_0 + k + min(2 sqrt(k), 2 sqrt(k_p) |ed|) per state and output.
    """
    spread = np.abs(W)
    damp = 2.0 * np.sqrt(kp) * ed

    def fits(k: float) -> bool:
        b = xdd0 + k + np.minimum(2.0 * np.sqrt(k), damp)
        reach = np.einsum("knm,km->kn", spread, b)
        return bool(np.all(u0 - reach >= lo) and np.all(u0 + reach <= hi))

    if not fits(0.0):
        raise ConfigError("the input limits leave no room for feedback at the sampled states: "
                          "the reference's own acceleration (xdd_0 = "
                          f"{np.round(xdd0, 6).tolist()}) already asks for more")  # fmt: skip
    low, high = 0.0, 1.0
    while fits(high):
        low, high = high, 2.0 * high
        if high > 1e12:
            return high
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if fits(mid) else (low, mid)
    return low


def write(exp: SystemExperiment, found: dict[str, Any], out: str | Path, force: bool,
          command: str) -> Path:  # fmt: skip
    """The design's folder: ``design.json`` and ``design.md``."""
    with folders.claim(out, force, 1 << 20) as claim:
        files.create(claim.tmp / "design.json", folders.strict_json(found))
        files.create(claim.tmp / "design.md", render(exp, found, command))
        return claim.commit({"varigain": __version__, "scenario": exp.name, "command": command,
                             "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")})  # fmt: skip


def render(exp: SystemExperiment, found: dict[str, Any], command: str) -> str:
    """The design in words: k_max, what it covers, and its check's verdict."""
    check = found["check"]
    unit = exp.system.units.get("output", "-")
    verdict = "**holds**" if check["holds"] else "**does not hold**"
    return "\n".join([
        f"# {exp.name}: k_max of {found['controller']} designed from the input limits", "",
        f"Made by `{command}`." if command else "", "",
        f"- **k_max** = {found['k_max'][0]:.6g} [{unit}/s^2] on every output (a_max = "
        f"xdd_0 + k_max + 2 sqrt(k_max) = {', '.join(f'{a:.6g}' for a in found['a_max'])}): "
        f"the largest that the states of its own run allow, bisected over "
        f"{len(found['runs'])} runs.",
        f"- **What it covers**: {found['covers']}.",
        f"- **Check**: a run with the designed k_max clipped its inputs on "
        f"{100 * check['clipped_fraction']:.3g} % of the samples (criterion: never), its peak "
        f"command {', '.join(f'{v:.4g}' for v in check['peak_input_commanded'])}: {verdict}.",
        "",
    ])  # fmt: skip
