"""Figures: Result in, matplotlib Figure out. The only module that imports matplotlib."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from varigain.output import files
from varigain.sim.result import Result

if TYPE_CHECKING:
    from matplotlib.figure import Figure

AXES = ("x", "y", "z", "rx", "ry", "rz")


def _unit(label: str) -> str:
    """A task axis's error unit on the figures: mm for a position, mrad for an orientation."""
    return "mrad" if label.startswith("r") else "mm"


COLOURS = ("tab:blue", "tab:orange", "tab:green")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (for figures drawn outside this module)."""
    return _plt()


def animation_classes() -> tuple[Any, Any]:
    """The animation classes: FuncAnimation and PillowWriter (GIFs, no program to install)."""
    _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    return FuncAnimation, PillowWriter


#: Time series longer than this are drawn as their per-bucket min/max envelope (below).
MAX_POINTS = 4000


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The series reduced to the minimum and maximum of each of MAX_POINTS/2 buckets.

    Figures are 880 to 1210 pixels wide, so 20,000 samples draw several per pixel column:
    keeping each bucket's extremes, in time order, draws the same picture (peaks and
    saturation spikes included) at a fraction of the rendering time.
    """
    n = t.shape[0]
    if n <= MAX_POINTS:
        return t, y
    width = -(-n // (MAX_POINTS // 2))  # samples per bucket, rounded up
    rows = -(-n // width)
    padded = np.concatenate([y, np.full(rows * width - n, y[-1])]).reshape(rows, width)
    start = np.arange(rows) * width
    lo = start + np.argmin(padded, axis=1)
    hi = start + np.argmax(padded, axis=1)
    index = np.minimum(np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1).ravel(), n - 1)
    return t[index], y[index]


def preload() -> None:
    """Import matplotlib and its pyplot now (about 0.5 s), e.g. before forking workers."""
    _plt()


def _margins(fig: Figure, height: float) -> None:
    # fixed margins in inches: tight_layout would draw every figure twice
    fig.subplots_adjust(left=0.11, right=0.97, top=1 - 0.55 / height, bottom=0.55 / height,
                        hspace=0.3, wspace=0.22)  # fmt: skip


def _stacked(rows: int, title: str) -> tuple[Figure, Any]:
    plt = _plt()
    height = 2.1 * rows + 0.8
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(8, height), squeeze=False)
    fig.suptitle(title)
    _margins(fig, height)
    return fig, axes[:, 0]


def errors_figure(result: Result, title: str, steady_start: float = 5.0,
                  labels: Sequence[str] | None = None) -> Figure:  # fmt: skip
    """Task errors x tilde per axis [mm, mrad] against time (the paper's Figs. 3, 4).

    Left: the whole run, opening transient included. Right: the steady window, where the
    error band of the two controllers differs by an order of magnitude.
    """
    plt = _plt()
    rows = result.error.shape[1]
    names = AXES[:rows] if labels is None else tuple(labels)
    height = 2.1 * rows + 0.8
    fig, axes = plt.subplots(rows, 2, figsize=(11, height), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1.4]})  # fmt: skip
    fig.suptitle(title)
    _margins(fig, height)
    steady = result.t >= steady_start
    for i in range(rows):
        full, zoom = axes[i]
        for ax, mask in ((full, slice(None)), (zoom, steady)):
            ax.plot(*_envelope(result.t[mask], 1e3 * result.error[mask, i]),
                    color=COLOURS[i % 3], lw=1.0)  # fmt: skip
            ax.axhline(0.0, color="k", lw=0.5)
            ax.grid(alpha=0.3)
        full.set_ylabel(f"error {names[i]} [{_unit(names[i])}]")
        if i == 0:
            full.set_title("whole run", fontsize=9)
            zoom.set_title(f"steady window t ≥ {steady_start:g} s", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    return fig


def joint_figure(result: Result, field: str, limit: np.ndarray, ylabel: str | Sequence[str],
                 title: str) -> Figure:  # fmt: skip
    """A per-joint signal (voltage or current) with its +- limit lines (Figs. 5, 6).

    ``ylabel`` is the signal's name and unit, or one per joint (a prismatic joint's effort
    is a force in N where a revolute one's is a torque in N m).
    """
    data = getattr(result, field)
    fig, axes = _stacked(data.shape[1], title)
    for j, ax in enumerate(axes):
        ax.plot(*_envelope(result.t, data[:, j]), color=COLOURS[j % 3], lw=1.0)
        for s in (1, -1):
            ax.axhline(s * limit[j], color="r", ls="--", lw=1.0,
                       label="limit" if s == 1 else None)  # fmt: skip
        sat = result.saturated[:, j]
        if sat.any():
            ax.plot(result.t[sat], data[sat, j], "r.", ms=2, label="saturated")
        ax.set_ylabel(f"joint {j + 1} {ylabel if isinstance(ylabel, str) else ylabel[j]}")
        ax.set_ylim(-1.15 * limit[j], 1.15 * limit[j])
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    return fig


def gains_figure(result: Result, kp_nominal: Sequence[float], title: str,
                 labels: Sequence[str] | None = None) -> Figure:  # fmt: skip
    """K_p per axis [1/s^2] against time, with the small-error value k_p (Fig. 7)."""
    fig, axes = _stacked(result.kp.shape[1], title)
    names = AXES[: result.kp.shape[1]] if labels is None else tuple(labels)
    for i, ax in enumerate(axes):
        ax.plot(*_envelope(result.t, result.kp[:, i]), color=COLOURS[i % 3], lw=1.0)
        ax.axhline(kp_nominal[i], color="k", ls=":", lw=1.0, label=f"k_p = {kp_nominal[i]:g}")
        ax.set_ylabel(f"K_p,{names[i]} [1/s²]")
        ax.set_ylim(0.0, 1.1 * kp_nominal[i])
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    return fig


def room_figure(result: Result, title: str, labels: Sequence[str] | None = None,
                floor: np.ndarray | None = None) -> Figure:  # fmt: skip
    """The drives law per axis [m/s^2].

    The room w s* the drives leave, and k_max + 2 sqrt(k_max), the feedback bound the law took
    from it (docs/modelling.md §9.2); ``floor``: the certified w s_min per axis, drawn dashed
    (:mod:`varigain.design.floor`).
    """
    fig, axes = _stacked(result.kmax.shape[1], title)
    names = AXES[: result.kmax.shape[1]] if labels is None else tuple(labels)
    bound = result.kmax + 2.0 * np.sqrt(result.kmax)
    for i, ax in enumerate(axes):
        ax.plot(*_envelope(result.t, result.room[:, i]), color="0.6", lw=1.0,
                label="room w s* the drives leave")  # fmt: skip
        ax.plot(*_envelope(result.t, bound[:, i]), color=COLOURS[i % 3], lw=1.0,
                label="k_max + 2√k_max the law took")  # fmt: skip
        ax.axhline(0.0, color="k", lw=0.5)
        if floor is not None:
            ax.axhline(floor[i], color="k", lw=1.0, ls="--", label="certified floor w s_min")
        ax.set_ylabel(f"{names[i]} [m/s²]")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    return fig


def path_figure(results: Sequence[Result], title: str) -> Figure:
    """The x-y path of each run against the desired one."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    ax.plot(results[0].x_des[:, 0], results[0].x_des[:, 1], "k-", lw=3, alpha=0.3,
            label="desired x_d")  # fmt: skip
    for r, colour in zip(results, COLOURS, strict=False):
        ax.plot(r.x[:, 0], r.x[:, 1], color=colour, lw=1.0, label=r.controller)
        ax.plot(r.x[0, 0], r.x[0, 1], "o", color=colour)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.subplots_adjust(left=0.14, right=0.96, top=0.92, bottom=0.11)
    return fig


def force_figure(
    results: Sequence[Result],
    title: str,
    target: float = 0.0,
    steady_start: float = 5.0,
    normal: np.ndarray | None = None,
) -> Figure:
    """The contact force of each run against time, and along the path (x) in the steady window.

    With the plane's outward ``normal``, the pressing force -f_m . n [N] (the drag is left
    out); else |f_m|. ``target``: the pressing part of f_d [N], drawn dashed when not zero.
    Where the controller read the force through a sensor model, its reading is drawn light
    behind the true force.
    """
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    label = "pressing force -f_m . n [N]" if normal is not None else "contact force |f_m| [N]"

    def measure(f: np.ndarray) -> np.ndarray:
        return -(f @ normal) if normal is not None else np.linalg.norm(f, axis=1)

    read = False
    for r, colour in zip(results, COLOURS, strict=False):
        mag = measure(r.force)
        if not np.array_equal(r.force_sensed, r.force):
            ax.plot(*_envelope(r.t, measure(r.force_sensed)), color=colour, lw=0.6, alpha=0.35,
                    label=None if read else "light: as the sensor read it")  # fmt: skip
            read = True
        ax.plot(*_envelope(r.t, mag), color=colour, lw=1.0, label=r.controller)
        steady = r.t >= steady_start
        ax2.plot(r.x[steady, 0], mag[steady], color=colour, lw=0.6, label=r.controller)
    for a in (ax, ax2):
        if target:
            a.axhline(target, color="k", ls="--", lw=0.8, label=f"target {target:g} N")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax.set_xlabel("time t [s]")
    ax2.set_xlabel(f"tool position x [m], t >= {steady_start:g} s")
    ax.legend(fontsize=8)
    ax.set_title(title)
    ax2.set_title("along the path")
    fig.tight_layout()
    return fig


def sweep_figure(
    scales: Sequence[float], rows: dict[str, dict[str, list[Any]]], title: str
) -> Figure:
    """Steady RMS error per axis and saturated fraction against the Coulomb scale."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5))
    styles = ("-", "--", ":")
    for (name, row), colour in zip(rows.items(), COLOURS, strict=False):
        rms = np.array(row["steady_rms_error_m"], dtype=float)
        for i in range(rms.shape[1]):
            ax1.plot(scales, 1e3 * rms[:, i], styles[i % 3], marker="o", ms=3, color=colour,
                     label=f"{name}, {AXES[i]}")  # fmt: skip
        ax2.plot(scales, row["saturated_fraction"], marker="o", color=colour, label=name)
        for s, failed in zip(scales, row.get("failed", []), strict=False):
            if failed:
                ax2.annotate("run failed", (s, 0.0), color=colour, fontsize=7, rotation=90,
                             xytext=(0, 5), textcoords="offset points")  # fmt: skip
    ax1.set_yscale("log")
    ax1.set_ylabel("steady RMS error [mm]")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=7, ncol=2)
    ax2.set_ylabel("saturated fraction [-]")
    ax2.set_xlabel("coulomb_scale [-] (factor on the data sheet's Coulomb friction)")
    ax2.set_xscale("symlog", linthresh=0.01)
    # one scale of 0 alone (a sweep of the friction-free plant) still gets an axis
    ax2.set_xlim(0.0, 1.1 * max(scales) if max(scales) > 0 else 1.0)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(title)
    _margins(fig, 6.5)
    return fig


def utilisation_figure(
    result: Result, current: np.ndarray, voltage: np.ndarray, limits: np.ndarray, title: str
) -> Figure:
    """|i| / i_max and |V| / V_max per joint against time, with the certified worst cases.

    ``limits`` is (i_max, V_max) per joint, shape (2, n); ``current`` and ``voltage`` the
    certified worst case per joint.
    """
    n = result.current.shape[1]
    fig, axes = _stacked(n, title)
    for j, ax in enumerate(axes):
        ax.plot(*_envelope(result.t, np.abs(result.current[:, j]) / limits[0, j]),
                color=COLOURS[0], lw=1.0, label="current |i| / i_max")  # fmt: skip
        ax.plot(*_envelope(result.t, np.abs(result.voltage[:, j]) / limits[1, j]),
                color=COLOURS[1], lw=1.0, label="voltage |V| / V_max")  # fmt: skip
        ax.axhline(current[j] / limits[0, j], color=COLOURS[0], ls="--", lw=1.0,
                   label="certified worst current")  # fmt: skip
        ax.axhline(voltage[j] / limits[1, j], color=COLOURS[1], ls="--", lw=1.0,
                   label="certified worst voltage")  # fmt: skip
        ax.axhline(1.0, color="r", lw=1.0, label="limit")
        ax.set_ylabel(f"joint {j + 1} utilisation")
        ax.set_ylim(0, 1.1)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time t [s]")
    return fig


def save(fig: Figure, path: Any) -> None:
    """Write a PNG whole (never through a link: :func:`varigain.output.files.replace`)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=110, format="png")
    files.replace(path, buffer.getvalue())
    _plt().close(fig)


def signals_figure(results: dict[str, Result], field: str, labels: Sequence[str], unit: str,
                   title: str, reference: str | None = None,
                   bounds: tuple[np.ndarray, np.ndarray] | None = None) -> Figure:  # fmt: skip
    """One row per component of ``field`` (a system's outputs, errors or inputs), a line per run.

    ``reference``: a field of the first run drawn dashed beside them (the output's reference);
    ``bounds``: (lower, upper) per component, drawn where finite (the inputs' limits).
    """
    first = next(iter(results.values()))
    rows = getattr(first, field).shape[1]
    fig, axes = _stacked(rows, title)
    for i, ax in enumerate(axes):
        if reference is not None:
            ax.plot(first.t, getattr(first, reference)[:, i], "k--", lw=0.8, label="reference")
        for k, (name, res) in enumerate(results.items()):
            ax.plot(*_envelope(res.t, getattr(res, field)[:, i]), color=COLOURS[k % 3], lw=1.0,
                    label=name)  # fmt: skip
        if bounds is not None:
            for b in (bounds[0][i], bounds[1][i]):
                if np.isfinite(b):
                    ax.axhline(b, color="r", ls=":", lw=1.0)
        ax.set_ylabel(f"{labels[i]} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    return fig
