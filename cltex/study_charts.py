"""The files ``cltex.study`` writes per study: a CSV of its rows and a PNG chart (error
against time with the Pareto front for ``TECHNIQUES``, error against the swept parameter
for ``MAPS``). Charts are drawn with matplotlib's ``Figure`` (no pyplot: no backend or
global state changes in the caller's session); matplotlib is the ``charts`` extra.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .errors import CltexError
from .study_results import (FRONT_RTOL, FULL, PEER_SERIES as PEER, QUICK, Chart, Measurement,
                            Point, pareto_front)


def cltex_front(rows) -> list[int]:
    """Indices into ``rows`` of the Pareto front (``FRONT_RTOL``) of cltex's own variants:
    the peers are drawn beside the front, not on it."""
    own = [i for i, r in enumerate(rows) if r.series[1] != PEER]
    front = pareto_front([rows[i].time_s for i in own], [rows[i].error for i in own],
                         FRONT_RTOL)
    return [own[k] for k in front.tolist()]

__all__ = ["cltex_front", "figure", "map_chart", "pareto_chart", "write_csv"]


def _params_text(params: dict) -> str:
    return "; ".join(f"{k}={v}" for k, v in params.items())


def write_csv(path: Path, rows, chart: Chart) -> None:
    """A study's CSV: ``Measurement`` rows (variant, parameters, time_s, error, error_unit,
    pareto: 1 on the front of cltex's variants with ``FRONT_RTOL``; peers carry peer=...
    in their parameters) or ``Point`` rows (variant, parameters,
    ``chart.x_name``, error, error_unit)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        if rows and isinstance(rows[0], Measurement):
            front = set(cltex_front(rows))
            w.writerow(["variant", "parameters", "time_s", "error", "error_unit", "pareto"])
            for i, r in enumerate(rows):
                w.writerow([r.variant, _params_text(r.params), f"{r.time_s:.6g}", f"{r.error:.6g}",
                            r.error_unit, int(i in front)])
        else:
            w.writerow(["variant", "parameters", chart.x_name, "error", "error_unit"])
            for p in rows:
                w.writerow([p.variant, _params_text(p.params), f"{p.x:.6g}", f"{p.error:.6g}",
                            p.error_unit])


def figure(width: float, height: float):
    """A matplotlib Figure and its axes, without pyplot (so no backend or global state
    changes in the caller's session)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise CltexError("study: charts need matplotlib; pip install 'cltex[charts]'") from None
    fig = Figure(figsize=(width, height), dpi=100)
    return fig, fig.subplots()


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_PEER_MARKERS = ("h", "p", "8", "d", ">", "<")


def pareto_chart(path: Path, rows: list[Measurement], chart: Chart, quick: bool) -> None:
    """A Pareto study's PNG: error against time (log-log), a curve per series (colour by
    group, marker by kind), the front (``FRONT_RTOL``) drawn as steps and its points
    labelled with their variants."""
    fig, ax = figure(12, 6 + 0.15 * len(chart.notes))
    groups = list(dict.fromkeys(r.series[0] for r in rows if r.series[1] != PEER))
    peers = list(dict.fromkeys(r.series[0] for r in rows if r.series[1] == PEER))
    kinds = list(dict.fromkeys(r.series[1] for r in rows if r.series[1] != PEER))
    from matplotlib import rcParams
    colours = rcParams["axes.prop_cycle"].by_key()["color"]
    for series in dict.fromkeys(r.series for r in rows):
        sel = [r for r in rows if r.series == series]
        if series[1] == PEER:               # peers: grey shades, thick, hollow markers
            k = peers.index(series[0])
            style = dict(marker=_PEER_MARKERS[k % len(_PEER_MARKERS)], ls=":", lw=1.6, ms=7,
                         color=str(0.15 + 0.5 * k / max(1, len(peers) - 1)),
                         mfc="white", label=f"peer: {series[0]}")
        else:
            c = colours[groups.index(series[0]) % len(colours)]
            m = _MARKERS[kinds.index(series[1]) % len(_MARKERS)]
            ls = "-" if kinds.index(series[1]) == 0 else "--"
            style = dict(marker=m, ls=ls, lw=0.8, ms=5, color=c, alpha=0.8,
                         label=", ".join(x for x in series if x))
        ax.plot([r.time_s for r in sel], [r.error for r in sel], **style)
    t = np.array([r.time_s for r in rows])
    e = np.array([r.error for r in rows])
    front = cltex_front(rows)
    ax.step(t[front], e[front], where="post", color="k", lw=1.5, zorder=3,
            label=f"Pareto front of cltex (steps > {FRONT_RTOL:.0%})")
    ax.scatter(t[front], e[front], s=90, facecolors="none", edgecolors="k", zorder=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{chart.xlabel} (median of {(QUICK if quick else FULL).repeats})")
    ax.set_ylabel(chart.ylabel)
    ax.set_title(chart.title + ("  (quick)" if quick else ""), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    bottom = 0.0
    if chart.notes:
        fig.text(0.01, 0.005, "\n".join(chart.notes), fontsize=7, va="bottom", ha="left")
        bottom = (len(chart.notes) * 0.13 + 0.1) / fig.get_figheight()
    fig.tight_layout(rect=(0, bottom, 1, 1))  # final axes geometry, then labels placed in it
    # the front's points, then each peer's most accurate point (grey)
    best = [min((i for i, r in enumerate(rows) if r.series == sr), key=lambda i: (e[i], t[i]))
            for sr in dict.fromkeys(r.series for r in rows if r.series[1] == PEER)]
    _label_points(fig, ax, [(t[i], e[i]) for i in front + best],
                  [rows[i].variant for i in front + best],
                  colours=["k"] * len(front) + ["0.35"] * len(best))
    fig.savefig(path, dpi=fig.dpi)


def _label_points(fig, ax, points, labels, fontsize=7, colours=None):
    """Annotate points with labels (to the right of the point, or to its left near the
    axes' right edge), each moved up or down in steps until its box (estimated from the
    text length) overlaps no label placed before."""
    placed = []
    scale = 72.0 / fig.dpi                              # display pixels -> points
    right = ax.get_window_extent().x1 * scale
    for k, ((x, y), text) in enumerate(zip(points, labels)):
        X, Y = (v * scale for v in ax.transData.transform((x, y)))
        w, h = 0.6 * fontsize * len(text), 1.2 * fontsize
        dx = 6 if X + 6 + w < right else -6 - w
        for dy in (3, -11, 13, -21, 23, -31, 33, -41, 43):
            box = (X + dx, Y + dy, X + dx + w, Y + dy + h)
            if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3]
                       for b in placed):
                break
        placed.append(box)
        ax.annotate(text, (x, y), xytext=(dx if dx > 0 else -6, dy), textcoords="offset points",
                    ha="left" if dx > 0 else "right", fontsize=fontsize, zorder=5,
                    color=colours[k] if colours else "k",
                    arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.4"}
                    if abs(dy) > 13 else None)


def map_chart(path: Path, points: list[Point], chart: Chart, quick: bool) -> None:
    """A stability map's PNG: error against x, a curve per variant, the chart's
    reference lines."""
    fig, ax = figure(8, 5)
    for k, name in enumerate(dict.fromkeys(p.variant for p in points)):
        sel = [p for p in points if p.variant == name]
        ax.plot([p.x for p in sel], [max(p.error, 1e-17) for p in sel], marker=_MARKERS[k % 8],
                label=name)
    for y, label in chart.hlines:
        ax.axhline(y, color="gray", ls=":", lw=1)
        ax.annotate(label, (0.01, y), xycoords=("axes fraction", "data"), xytext=(0, 3),
                    textcoords="offset points", color="gray", fontsize=8)
    ax.set_xscale("log" if chart.xlog else "linear")
    ax.set_yscale("log" if chart.ylog else "linear")
    ax.set_xlabel(chart.xlabel)
    ax.set_ylabel(chart.ylabel)
    ax.set_title(chart.title + ("  (quick)" if quick else ""), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)
