"""A sweep store's report.md and figures, drawn from the store alone (``--report DIR``).

The swept keys are the columns whose names are scenario key paths (they hold a dot); the
metrics' columns do not. One swept key gives line plots of the steady RMS error per axis and
the saturated fraction against it; two give heat maps per controller, and a diverging map of
the first controller's error over the second's; more give the table only.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from varigain.errors import OutputError
from varigain.sweep.store import MANIFEST, SIGNATURE, Store

#: Rows of the report's table at most (the store holds them all).
TABLE_ROWS = 200


def _store(path: Path) -> Store:
    try:
        ok = json.loads((path / MANIFEST).read_text()).get("store") == SIGNATURE
    except (OSError, ValueError, AttributeError):
        ok = False
    if not ok:
        raise OutputError(f"--report {path}: not a varigain sweep store (no {MANIFEST})")
    return Store(path)


def _rms_columns(df: Any) -> list[str]:
    return sorted(c for c in df.columns if c.startswith("steady_rms_error_m_"))


def redraw(path: str | Path) -> Path:
    """Write report.md (and its figures) into the store at ``path``; returns report.md."""
    from varigain.sweep import need_extra

    need_extra()
    path = Path(path)
    store = _store(path)
    df = store.frame()
    keys = sorted(c for c in df.columns if "." in c) if not df.empty else []
    manifest = json.loads((path / MANIFEST).read_text())
    invalid = json.loads((path / "invalid.json").read_text()) if (
        path / "invalid.json").exists() else []  # fmt: skip
    lines = ["# varigain sweep", ""]
    if manifest.get("command"):
        lines += [f"Store made by `{manifest['command']}`.", ""]
    ok = df[df["status"] == "ok"] if not df.empty else df
    failed = df[df["status"] == "failed"] if not df.empty else df
    lines += [f"{len(df)} stored points ({len(ok)} ok, {len(failed)} failed), "
              f"{len(invalid)} invalid in the last run; swept: "
              f"{', '.join(f'`{k}`' for k in keys) or 'nothing yet'}.", ""]  # fmt: skip
    figures = _figures(ok, keys, path) if len(ok) else []
    for name, caption in figures:
        lines += [f"**{caption}**", "", f"![{name}]({name})", ""]
    rms = _rms_columns(df)
    if len(ok):
        lines += ["## Points", "", "| " + " | ".join([*keys, "controller", "steady RMS [mm]",
                                                    "saturated fraction"]) + " |",
                  "|" + "---|" * (len(keys) + 3)]  # fmt: skip
        for _, r in ok.head(TABLE_ROWS).iterrows():
            err = ", ".join(f"{1e3 * r[c]:.3g}" for c in rms)
            cells = [*(f"{r[k]:.6g}" for k in keys), r["controller"], err,
                     f"{r['saturated_fraction']:.3g}"]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        if len(ok) > TABLE_ROWS:
            lines.append(f"\n({len(ok) - TABLE_ROWS} more rows in the store.)")
        lines.append("")
    if len(failed):
        lines += ["## Failed points", ""]
        lines += [f"- {dict((k, r[k]) for k in keys)} ({r['controller']}): {r['error']}"
                  for _, r in failed.iterrows()]  # fmt: skip
        lines.append("")
    if invalid:
        lines += ["## Invalid points", ""]
        lines += [f"- {p['values']} ({p['controller']}): {p['error']}" for p in invalid]
        lines.append("")
    out = path / "report.md"
    tmp = path / ".report.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out)
    return out


def _figures(ok: Any, keys: list[str], path: Path) -> list[tuple[str, str]]:
    from varigain import plots

    plt = plots.pyplot()
    rms = _rms_columns(ok)
    ctrls = list(dict.fromkeys(ok["controller"]))
    out: list[tuple[str, str]] = []
    if len(keys) == 1:
        (k,) = keys
        fig, axes = plt.subplots(len(rms) + 1, 1, figsize=(7, 2.2 * (len(rms) + 1)), sharex=True)
        for c in ctrls:
            part = ok[ok["controller"] == c].sort_values(k)
            for ax, col in zip(axes, rms, strict=False):
                ax.plot(part[k], 1e3 * part[col], marker="o", label=c)
                ax.set_ylabel(f"steady RMS, axis {col[-1]} [mm]")
                ax.set_yscale("log")
            axes[-1].plot(part[k], part["saturated_fraction"], marker="o", label=c)
        axes[-1].set_ylabel("saturated fraction")
        axes[-1].set_xlabel(k)
        axes[0].legend()
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        plots.save(fig, path / "sweep_lines.png")
        out.append(("sweep_lines.png", f"Steady RMS error and saturation against {k}"))
    elif len(keys) == 2:
        kx, ky = keys
        grids = {}
        for c in ctrls:
            part = ok[ok["controller"] == c]
            table = part.assign(err=part[rms].max(axis=1)).pivot_table(
                index=ky, columns=kx, values="err", aggfunc="mean")  # fmt: skip
            grids[c] = table
        fig, axes = plt.subplots(1, len(ctrls), figsize=(5 * len(ctrls), 4), squeeze=False)
        for ax, (c, t) in zip(axes[0], grids.items(), strict=True):
            im = ax.imshow(np.log10(1e3 * t.to_numpy()), origin="lower", aspect="auto")
            _ticks(ax, t, kx, ky)
            ax.set_title(f"{c}: log10 worst-axis steady RMS [mm]", fontsize=10)
            fig.colorbar(im, ax=ax)
        fig.tight_layout()
        plots.save(fig, path / "sweep_heat.png")
        out.append(("sweep_heat.png", f"Steady RMS error over {kx} and {ky}"))
        if len(ctrls) >= 2:
            a, b = ctrls[0], ctrls[1]
            ratio = np.log10(grids[a].to_numpy() / grids[b].to_numpy())
            fig, ax = plt.subplots(figsize=(6.5, 4.5))
            lim = np.nanmax(np.abs(ratio)) or 1.0
            im = ax.imshow(ratio, origin="lower", aspect="auto", cmap="RdBu_r", vmin=-lim,
                           vmax=lim)  # fmt: skip
            _ticks(ax, grids[a], kx, ky)
            ax.set_title(f"log10 of worst-axis steady RMS, {a} / {b}\n(blue: {a} better, "
                         f"red: {b} better)", fontsize=10)  # fmt: skip
            fig.colorbar(im, ax=ax)
            fig.tight_layout()
            plots.save(fig, path / "sweep_ratio.png")
            out.append(("sweep_ratio.png", f"{a} against {b} over {kx} and {ky}"))
    return out


def _ticks(ax: Any, t: Any, kx: str, ky: str) -> None:
    ax.set_xticks(range(len(t.columns)), [f"{v:.3g}" for v in t.columns], rotation=45)
    ax.set_yticks(range(len(t.index)), [f"{v:.3g}" for v in t.index])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
