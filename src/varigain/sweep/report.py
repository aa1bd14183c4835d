"""A sweep store's report.md and figures, drawn from the store alone (``--report DIR``).

The swept keys are the columns whose names are scenario key paths (they hold a dot); the
metrics' columns do not. One numeric swept key gives line plots of the steady RMS error per axis
and the saturated fraction against it; two give heat maps per controller, and a diverging map
of the first controller's error over the second's. Further keys (and keys whose values are
vectors, stored as their text) give small multiples: a panel per combination of their values,
up to :data:`MAX_FACETS`; beyond that, the table only.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from varigain.errors import OutputError
from varigain.output import files, html_report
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


def _worst(df: Any) -> Any:
    """Each row's worst-axis steady RMS error [m]."""
    return df[_rms_columns(df)].max(axis=1)


def redraw(path: str | Path, progress: Callable[[str], None] = print) -> Path:
    """Write report.md (and its figures) into the store at ``path``; returns report.md.

    Damaged chunks are set aside first (:meth:`Store.set_aside_damaged`, with a warning
    each), so the report is of the readable rest.
    """
    from varigain.sweep import need_extra

    need_extra()
    path = Path(path)
    store = _store(path)
    store.set_aside_damaged(progress)
    df = store.frame(lambda c: "." in c or c.startswith(("steady_rms_error_m_", "saturated_"))
                     or c in ("key", "controller", "status", "error"))  # fmt: skip
    keys = sorted(c for c in df.columns if "." in c) if not df.empty else []
    manifest = json.loads((path / MANIFEST).read_text())
    if not df.empty:  # the laws in the order the sweeps gave them
        given = [c for c in manifest.get("controllers", []) if isinstance(c, str)]
        order = {c: i for i, c in enumerate(dict.fromkeys([*given, *df["controller"]]))}
        df = df.sort_values(keys, kind="stable") if keys else df
        df = df.iloc[df["controller"].map(order).argsort(kind="stable")]
    invalid = store.read_invalid(progress)
    lines = ["# varigain sweep", ""]
    if manifest.get("command"):
        lines += [f"Store made by `{manifest['command']}`.", ""]
    ok = df[df["status"] == "ok"] if not df.empty else df
    failed = df[df["status"] == "failed"] if not df.empty else df
    lines += [f"{len(df)} stored points ({len(ok)} ok, {len(failed)} failed), "
              f"{len(invalid)} invalid in the last run; swept: "
              f"{', '.join(f'`{k}`' for k in keys) or 'nothing yet'}.", ""]  # fmt: skip
    unit = error_unit(manifest)
    figures = _figures(ok, keys, path, unit) if len(ok) else []
    for name, caption in figures:
        lines += [f"**{caption}**", "", f"![{name}]({name})", ""]
    rms = _rms_columns(df)
    if len(ok) and keys:
        lines += wins(df, keys, unit)
    if len(ok):
        lines += ["## Points", "", "| " + " | ".join([*keys, "controller",
                                                    f"steady RMS [{unit[1]}]",
                                                    "saturated fraction"]) + " |",
                  "|" + "---|" * (len(keys) + 3)]  # fmt: skip
        for _, r in ok.head(TABLE_ROWS).iterrows():
            err = ", ".join(f"{unit[0] * r[c]:.3g}" for c in rms)
            cells = [*(_fmt(r[k]) for k in keys), r["controller"], err,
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
    text = "\n".join(lines) + "\n"
    files.replace(out, text)
    files.replace(
        path / "report.html", html_report.page(text, path, f"varigain sweep: {path.name}")
    )
    return out


def error_unit(manifest: dict[str, Any]) -> tuple[float, str]:
    """The factor and the label the report shows the stored RMS errors with.

    The store keeps them in the scenario's output unit (its manifest's ``error_unit``, "m" for
    an arm and for stores made before it was written): an arm's in mm, a system's in its own.
    """
    stored = manifest.get("error_unit", "m")
    return (1e3, "mm") if stored == "m" else (1.0, str(stored))


def wins(df: Any, keys: list[str], unit: tuple[float, str] = (1e3, "mm")) -> list[str]:
    """The section "Where each law wins", over the cells (combinations of the swept values).

    Per law: the cells where it ran to the end, where it never saturated, where its worst-axis
    steady RMS error is the smallest of all the laws that ran there, the smallest among those
    that never saturated, and below the first law's; with two numeric keys, a map of the cells'
    winners among the laws that never saturated. Empty when only one law ran.
    """
    ctrls = list(dict.fromkeys(df["controller"]))
    if len(ctrls) < 2:
        return []
    t = df.assign(err=_worst(df), clean=df["saturated_fraction"] == 0)
    t = t.assign(ok=t["status"] == "ok", err=t["err"].where(t["status"] == "ok"))
    cells = list(t.groupby(keys, sort=True))
    first = ctrls[0]
    tally = {c: dict.fromkeys(("ran", "clean", "best", "best_clean", "beats"), 0) for c in ctrls}
    winner: dict[tuple[Any, ...], str] = {}
    for values, cell in cells:
        ran = cell[cell["ok"]]
        by = dict(zip(ran["controller"], zip(ran["err"], ran["clean"], strict=True),
                      strict=True))  # fmt: skip
        clean = {c: e for c, (e, k) in by.items() if k}
        for c, (e, k) in by.items():
            tally[c]["ran"] += 1
            tally[c]["clean"] += int(k)
            tally[c]["beats"] += int(c != first and first in by and e < by[first][0])
        if by:
            tally[min(by, key=lambda c: by[c][0])]["best"] += 1
        if clean:
            best = min(clean, key=clean.__getitem__)
            tally[best]["best_clean"] += 1
            winner[values if isinstance(values, tuple) else (values,)] = best
    n = len(cells)
    out = ["## Where each law wins", "",
           f"Over the {n} cells (each combination of {', '.join(f'`{k}`' for k in keys)}): "
           "where each law ran to the end, never saturated, had the smallest worst-axis "
           "steady RMS error of all the laws that ran there, the smallest among those that "
           f"never saturated, and a smaller one than {first}.", "",
           f"| law | ran | never saturated | best | best never saturated | better than {first} "
           f"| median worst-axis steady RMS [{unit[1]}] |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in ctrls:
        k = tally[c]
        mine = t[(t["controller"] == c) & t["ok"]]["err"]
        median = f"{unit[0] * mine.median():.3g}" if len(mine) else "—"
        beats = "—" if c == first else str(k["beats"])
        out.append(f"| {c} | {k['ran']} | {k['clean']} | {k['best']} | {k['best_clean']} "
                   f"| {beats} | {median} |")  # fmt: skip
    numeric = [k for k in keys if t[k].dtype.kind in "fiu"]
    if len(keys) == 2 and len(numeric) == 2 and winner:
        kx, ky = sorted(keys, key=lambda k: -t[k].nunique())
        xs, ys = sorted(t[kx].unique()), sorted(t[ky].unique())
        out += ["", f"The winner among the laws that never saturated, per cell (rows `{ky}`, "
                f"columns `{kx}`; — where none did):", "",
                "| " + " | ".join([ky, *(_fmt(x) for x in xs)]) + " |",
                "|" + "---|" * (len(xs) + 1)]  # fmt: skip
        for y in ys:
            cells_y = []
            for x in xs:
                pos = {kx: x, ky: y}
                cells_y.append(winner.get(tuple(pos[k] for k in keys), "—"))
            out.append("| " + " | ".join([_fmt(y), *cells_y]) + " |")
    return out + [""]


#: Panels of small multiples at most; a sweep with more combinations of its other keys gets
#: the table only (the store holds every row for the reader's own plots).
MAX_FACETS = 12


def _layout(ok: Any, keys: list[str]) -> tuple[list[str], list[str]]:
    """The map's axes (the one or two numeric keys with the most values) and the facet keys."""
    numeric = [k for k in keys if ok[k].dtype.kind in "fiu"]
    axes = sorted(numeric, key=lambda k: -ok[k].nunique())[:2]
    return [k for k in keys if k in axes], [k for k in keys if k not in axes]


def _facets(ok: Any, by: list[str]) -> list[tuple[str, Any]]:
    """(title, rows) for each combination of the facet keys' values."""
    if not by:
        return [("", ok)]
    out = []
    for values, part in ok.groupby(by, sort=True):
        values = values if isinstance(values, tuple) else (values,)
        out.append((", ".join(f"{k} = {_fmt(v)}" for k, v in zip(by, values, strict=True)), part))
    return out


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, int | float | np.number) else str(v)


def _figures(ok: Any, keys: list[str], path: Path,
             unit: tuple[float, str]) -> list[tuple[str, str]]:  # fmt: skip
    from varigain.output import plots

    axes_keys, by = _layout(ok, keys)
    facets = _facets(ok, by)
    if not axes_keys or len(facets) > MAX_FACETS:
        return []
    plt = plots.pyplot()
    rms = _rms_columns(ok)
    ctrls = list(dict.fromkeys(ok["controller"]))
    out: list[tuple[str, str]] = []
    across = f" (one panel per {', '.join(by)})" if by else ""
    if len(axes_keys) == 1:
        (k,) = axes_keys
        rows, cols = len(rms) + 1, len(facets)
        fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols + 2, 2.2 * rows), sharex=True,
                                 squeeze=False)  # fmt: skip
        for j, (title, part) in enumerate(facets):
            for c in ctrls:
                line = part[part["controller"] == c].sort_values(k)
                for i, col in enumerate(rms):
                    axes[i, j].plot(line[k], unit[0] * line[col], marker="o", label=c)
                    axes[i, j].set_yscale("log")
                axes[-1, j].plot(line[k], line["saturated_fraction"], marker="o", label=c)
            axes[0, j].set_title(title, fontsize=9)
            axes[-1, j].set_xlabel(k)
        for i, col in enumerate(rms):
            axes[i, 0].set_ylabel(f"steady RMS, axis {col[-1]} [{unit[1]}]")
        axes[-1, 0].set_ylabel("saturated fraction")
        axes[0, 0].legend()
        for ax in axes.flat:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        plots.save(fig, path / "sweep_lines.png")
        out.append(("sweep_lines.png", f"Steady RMS error and saturation against {k}{across}"))
        return out
    kx, ky = axes_keys
    grids = [g for _, g in maps(ok, keys)]
    cmap = plt.get_cmap("viridis").with_extremes(bad="lightgrey")
    diverging = plt.get_cmap("RdBu_r").with_extremes(bad="lightgrey")
    # one colour scale for every panel, so that the laws compare by colour
    logs = [np.log10(unit[0] * t.to_numpy()) for g in grids for t in g.values()]
    finite = np.concatenate([v[np.isfinite(v)] for v in logs])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    # one facet: the laws wrapped three to a row; else a row per facet, a column per law
    cols = min(3, len(ctrls)) if len(facets) == 1 else len(ctrls)
    rows = -(-len(ctrls) // cols) if len(facets) == 1 else len(facets)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4 * rows), squeeze=False)
    panels = axes.reshape(len(facets), -1) if len(facets) > 1 else axes.reshape(1, -1)
    for ax in panels[0][len(ctrls) :] if len(facets) == 1 else []:
        ax.set_visible(False)
    for i, ((title, _), grid) in enumerate(zip(facets, grids, strict=True)):
        for ax, (c, t) in zip(panels[i], grid.items(), strict=False):
            im = ax.imshow(np.log10(unit[0] * t.to_numpy()), origin="lower", aspect="auto",
                           cmap=cmap,
                           vmin=lo, vmax=hi)  # fmt: skip
            _ticks(ax, t, kx, ky)
            head = f"{title}\n" if title else ""
            ax.set_title(f"{head}{c}: log10 worst-axis steady RMS [{unit[1]}]", fontsize=9)
            fig.colorbar(im, ax=ax)
    fig.tight_layout()
    plots.save(fig, path / "sweep_heat.png")
    grey = "; grey: no run stored or the run failed (listed below)"
    out.append(("sweep_heat.png", f"Steady RMS error over {kx} and {ky}{across}{grey}"))
    if len(ctrls) < 2:
        return out
    a, b = ctrls[0], ctrls[1]
    ratios = [np.log10(g[a].to_numpy() / g[b].to_numpy()) for g in grids]
    lim = max((float(np.nanmax(np.abs(r))) for r in ratios if np.isfinite(r).any()),
              default=1.0) or 1.0  # fmt: skip
    cols = min(len(facets), 3)
    rows = -(-len(facets) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 4.8 * rows), squeeze=False)
    for ax in axes.flat[len(facets) :]:
        ax.set_visible(False)
    for ax, (title, _), g, r in zip(axes.flat, facets, grids, ratios, strict=False):
        im = ax.imshow(r, origin="lower", aspect="auto", cmap=diverging, vmin=-lim, vmax=lim)
        _ticks(ax, g[a], kx, ky)
        head = f"{title}\n" if title else ""
        ax.set_title(f"{head}log10 of worst-axis steady RMS, {a} / {b}\n(blue: {a} better, "
                     f"red: {b} better)", fontsize=9)  # fmt: skip
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    plots.save(fig, path / "sweep_ratio.png")
    out.append(("sweep_ratio.png", f"{a} against {b} over {kx} and {ky}{across}{grey}"))
    return out


def maps(ok: Any, keys: list[str]) -> list[tuple[str, dict[str, Any]]]:
    """Per panel, each controller's worst-axis steady RMS error [m] over the map's two keys.

    Every controller's table has every value of both keys (NaN where it has no ok run), so
    that cells of two controllers are compared cell by cell.
    """
    (kx, ky), by = _layout(ok, keys)
    xs, ys = sorted(ok[kx].unique()), sorted(ok[ky].unique())
    out = []
    for title, part in _facets(ok, by):
        grid = {}
        for c in dict.fromkeys(ok["controller"]):
            mine = part[part["controller"] == c]
            table = mine.assign(err=_worst(mine)).pivot_table(
                index=ky, columns=kx, values="err", aggfunc="mean")  # fmt: skip
            grid[c] = table.reindex(index=ys, columns=xs)
        out.append((title, grid))
    return out


def _ticks(ax: Any, t: Any, kx: str, ky: str) -> None:
    ax.set_xticks(range(len(t.columns)), [f"{v:.3g}" for v in t.columns], rotation=45)
    ax.set_yticks(range(len(t.index)), [f"{v:.3g}" for v in t.index])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
