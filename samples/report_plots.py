# SPDX-License-Identifier: GPL-3.0-or-later
"""Plots and tables for samples/report.py: log-log error-vs-time scatter plots with the Pareto
front marked (one colour per method), the Pareto analysis itself, and the Markdown table."""
from __future__ import annotations

import math
from typing import Iterable, Optional

# Method families and their colours (one colour per method; grids share one hue per
# interpolation, markers tell N apart).
COLOURS = {
    "d2vr linear": "#1f77b4",
    "d2vr catmull-rom": "#2ca02c",
    "d2vr bspline": "#17becf",
    "d2vr linear spectral-gradient": "#9467bd",
    "d2vr catmull-rom spectral-gradient": "#8c564b",
    "grid linear": "#d62728",
    "grid catmull-rom": "#ff7f0e",
}
GRID_MARKERS = {16: "v", 32: "s", 48: "p", 64: "D", 128: "^", 256: "o"}


def family(row: dict) -> str:
    spectral = " spectral-gradient" if row.get("gradient") == "spectral" else ""
    return f"{row['method']} {row['interpolation']}{spectral}"


def pareto_front(points: Iterable[tuple[float, float, dict]]) -> list[tuple[float, float, dict]]:
    """Points (time, error, row) not dominated by any other (less time and less error), by time."""
    pts = sorted((p for p in points if p[0] > 0 and p[1] > 0 and math.isfinite(p[1])), key=lambda p: (p[0], p[1]))
    front, best = [], math.inf
    for p in pts:
        if p[1] < best:
            front.append(p)
            best = p[1]
    return front


def best_within(rows: list[dict], time_key: str, err_key: str, budget: float, fam_prefix: str) -> Optional[dict]:
    """The row of lowest error among those of a method family prefix ('d2vr', 'grid') that fit in
    the time budget, or None."""
    ok = [r for r in rows if r["method"].startswith(fam_prefix) and r[time_key] <= budget and math.isfinite(r[err_key])]
    return min(ok, key=lambda r: r[err_key]) if ok else None


def crossover_table(rows: list[dict], time_key: str, err_key: str, budgets: list[float]) -> list[dict]:
    """For each budget, the best D2VR and the best grid configuration (errors and names)."""
    out = []
    for b in budgets:
        d = best_within(rows, time_key, err_key, b, "d2vr")
        g = best_within(rows, time_key, err_key, b, "grid")
        winner = None
        if d and g:
            winner = "d2vr" if d[err_key] < g[err_key] else "grid"
        elif d or g:
            winner = "d2vr" if d else "grid"
        out.append({"budget_s": b, "d2vr": d and {"error": d[err_key], "config": d["config"]},
                    "grid": g and {"error": g[err_key], "config": g["config"]}, "winner": winner})
    return out


def plot_error_vs_time(path: str, panels: list[dict], title: str, dpi: int = 110) -> None:
    """One figure, one panel per dict: {'title', 'rows', 'err_key', 'err_label', 'time_keys'}.
    time_keys: [(key, label, filled)] -- several times per row (e.g. render only, recon + render)
    are drawn as filled / hollow markers of the row's colour; the Pareto front is taken over the
    first (the total) time key."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.8), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        rows = [r for r in panel["rows"] if math.isfinite(r[panel["err_key"]]) and r[panel["err_key"]] > 0]
        seen = set()
        groups: dict = {}  # (colour, marker, filled) -> ([t], [e]): one scatter call per group (fast)
        for r in rows:
            fam = family(r)
            colour = COLOURS.get(fam, "#7f7f7f")
            marker = GRID_MARKERS.get(int(r["N"]), "o") if r["method"] == "grid" else ("o" if r["octree"] else "x")
            for key, _label, filled in panel["time_keys"]:
                if r[key] > 0:
                    g = groups.setdefault((colour, marker, filled), ([], []))
                    g[0].append(r[key])
                    g[1].append(r[panel["err_key"]])
            seen.add(fam)
        for (colour, marker, filled), (ts, es) in groups.items():
            if marker == "x":
                ax.scatter(ts, es, marker=marker, c=colour, s=28, linewidths=1.2, alpha=1.0 if filled else 0.45)
            else:
                ax.scatter(ts, es, marker=marker, facecolors=colour if filled else "none", edgecolors=colour, s=30,
                           linewidths=1.1)
        key0 = panel["time_keys"][0][0]
        front = pareto_front((r[key0], r[panel["err_key"]], r) for r in rows)
        if front:
            xs, ys = [], []
            for k, (t, e, _r) in enumerate(front):
                if k:
                    xs.append(t)
                    ys.append(ys[-1])
                xs.append(t)
                ys.append(e)
            ax.plot(xs, ys, color="black", lw=1.0, ls="--", zorder=0)
            ax.scatter([p[0] for p in front], [p[1] for p in front], s=110, facecolors="none", edgecolors="black",
                       linewidths=0.8, zorder=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s): " + ", ".join(
            f"{lab} ({'filled' if f else 'hollow'})" for _k, lab, f in panel["time_keys"]) if len(panel["time_keys"]) > 1
            else "wall time (s): " + panel["time_keys"][0][1])
        ax.set_ylabel(panel["err_label"])
        ax.set_title(panel["title"], fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        handles = [Line2D([], [], marker="o", ls="", color=COLOURS.get(f, "#7f7f7f"), label=f) for f in sorted(seen)]
        handles.append(Line2D([], [], ls="--", color="black", label="Pareto front (first time)"))
        handles.append(Line2D([], [], marker="x", ls="", color="#555555", label="d2vr octree off"))
        handles.append(Line2D([], [], marker="o", ls="", mfc="none", color="#555555", label="grid N: v16 s32 D64 ^128 o256"))
        ax.legend(handles=handles, fontsize=7, loc="best")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def markdown_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """A Markdown table; columns are (key, header, format)."""
    head = "| " + " | ".join(h for _k, h, _f in columns) + " |"
    sep = "|" + "|".join("---:" if f else "---" for _k, _h, f in columns) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for k, _h, f in columns:
            v = r.get(k, "")
            if f and isinstance(v, (int, float)):
                cells.append("–" if isinstance(v, float) and not math.isfinite(v) else format(v, f))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
