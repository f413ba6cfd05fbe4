# SPDX-License-Identifier: GPL-3.0-or-later
"""Error against run time: which configuration to pick for a time budget.

Rows are dicts of one measured configuration each (``samples/report.py`` writes them: a method
``"d2vr"`` or ``"grid"``, times such as ``t_total`` and ``t_render``, errors such as
``img_rms``, and a ``config`` name). Used by the report and testable without it.
"""
from __future__ import annotations

import math
from typing import Iterable, Optional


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
