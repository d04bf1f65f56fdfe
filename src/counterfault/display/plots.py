"""Figures of results, built as :class:`matplotlib.figure.Figure` objects (never pyplot).

Each function takes the result (duck-typed), draws into the Axes given (``ax``: one per
panel) or a new figure, and returns the figure; :func:`saved` writes it where asked.  The
CLI's PNG files (``counterfault.report``) are these figures saved.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ZERO_C = 273.15


def axes_for(
    n: int, ax: Any, figsize: tuple[float, float], *, sharex: bool = True, cols: int = 1
) -> tuple[Any, list[Any], bool]:
    """(figure, ``n`` Axes, whether the figure is new): the Axes given, or a new figure of
    ``n`` panels (``cols`` side by side; else stacked)."""
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    if ax is None:
        fig = Figure(figsize=figsize)
        if cols == 1:
            grid = fig.subplots(n, 1, sharex=sharex, squeeze=False)[:, 0]
        else:
            grid = fig.subplots(1, n, squeeze=False)[0]
        return fig, list(grid), True
    given = [ax] if isinstance(ax, Axes) else list(np.ravel(np.asarray(ax, dtype=object)))
    bad = [type(a).__name__ for a in given if not isinstance(a, Axes)]
    if bad:
        raise TypeError(f"ax must be a matplotlib Axes or a sequence of Axes, got {bad[0]}")
    if len(given) != n:
        raise ValueError(f"ax: this figure has {n} panel(s); give {n} Axes (got {len(given)})")
    return given[0].figure, given, False


def saved(fig: Any, path: str | os.PathLike[str] | None, dpi: int = 110) -> Any:
    """``fig``, also written to ``path`` when given (the format by its suffix)."""
    if path is not None:
        if not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi)
    return fig


def trajectory_plot(res: Any, world: int | str = 0, *, ax: Any = None) -> Any:
    """The panels the plant declares (``Plant.panels``) for one world of a batch result."""
    w = res.index(world)
    if not res.recorded(w):
        raise ValueError(
            f"world {res.names[w]!r} has no recorded trajectory (record_rate=None or"
            " record_worlds): nothing to plot"
        )
    t = res.time
    panels = [(p.ylabel, p.channels, p.offset) for p in res.plant.panels] or [
        (name, ((name, name),), 0.0) for name in res.plant.state_names
    ]
    fig, axes, new = axes_for(len(panels), ax, (9, 2.25 * len(panels)))
    for a, (ylabel, channels, offset) in zip(axes, panels, strict=True):
        for k, (name, label) in enumerate(channels):
            style: dict[str, Any] = {"lw": 0.8, "label": label}
            if name == "ref" or name.startswith("ref_"):
                style.update(color="k", ls="--", lw=1)
            elif len(channels) > 1 and name.endswith("_meas") and k == 0:
                style.update(lw=0.5, alpha=0.6)
            a.plot(t, res.channel(name, w) - offset, **style)
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
        if len(channels) > 1:
            a.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    if new:
        fig.suptitle(f"{res.names[w]}")
        fig.tight_layout()
    return fig


def comparison_plot(ex: Any, *, ax: Any = None) -> Any:
    """Factual against counterfactual worlds, in the panels of the plant's symptom set."""
    res = ex.result
    if res.records is None:
        raise ValueError(
            "nothing was recorded (record_rate=None): explain with a record_rate to plot"
        )
    t = res.time
    panels = ex.symptom_set.panels(ex.settings, ex.symptoms)
    fig, axes, new = axes_for(len(panels), ax, (10, 3.0 * len(panels)))
    shown = [b for b in ex.branches if not b.negative_control and res.recorded(b.name)]
    meas = f"{res.plant.controlled}_meas"
    for k, b in enumerate(shown):
        w = res.index(b.name)
        style = {"lw": 1.2 if k == 0 else 0.8, "alpha": 1.0 if k == 0 else 0.8, "label": b.name}
        for a, p in zip(axes, panels, strict=True):
            if p.channel == "error":
                y = res.channel("ref", w) - res.channel(meas, w)
            else:
                y = res.channel(p.channel, w) - p.offset
            a.plot(t, y, **style)
    for a, p in zip(axes, panels, strict=True):
        if p.sector is not None:
            name, centre, half = p.sector
            th = res.channel(name, 0)
            d = np.abs((th - centre + np.pi) % (2 * np.pi) - np.pi)
            a.fill_between(
                t,
                0,
                1,
                where=d <= half,
                transform=a.get_xaxis_transform(),
                color="red",
                alpha=0.12,
                lw=0,
                label="diagnostic sector (factual)",
            )
        for value, label in p.lines:
            a.axhline(value, color="red", ls="--", lw=1, label=label)
        a.set_ylabel(p.ylabel)
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    if new:
        fig.suptitle(f"{ex.scenario}: factual vs counterfactual worlds")
        fig.tight_layout()
    return fig


def _colours() -> Sequence[Any]:
    import matplotlib

    return matplotlib.colormaps["tab10"].colors


def _stack(ax: Any, x: float, base: float, parts: list[float], colours: Any, width: float = 0.35):
    """Bars from ``base``: positive parts stacked upwards, negative ones downwards."""
    up, down = base, base
    for v, c in zip(parts, colours, strict=True):
        if v >= 0:
            ax.bar(x, v, width, bottom=up, color=c, edgecolor="white", lw=0.5)
            up += v
        else:
            ax.bar(x, v, width, bottom=down, color=c, edgecolor="white", lw=0.5)
            down += v


def attribution_plot(a: Any, *, ax: Any = None) -> Any:
    """Stacked bars per score: from v(none) up to v(all), each fault's Shapley and Banzhaf."""
    from matplotlib.patches import Rectangle

    scs = [s for s in a.shown_scores if s in a.shapley]
    if not scs:
        raise ValueError("the attribution has no displayed score to plot")
    colours = _colours()
    cols = [colours[i % 10] for i in range(len(a.faults))]
    fig, axes, new = axes_for(len(scs), ax, (3.2 * len(scs) + 1.5, 4.2), cols=len(scs))
    for axx, s in zip(axes, scs, strict=True):
        v0, v1 = a.table[()].scores[s], a.table[a.faults].scores[s]
        _stack(axx, 0, v0, [a.shapley[s][f] for f in a.faults], cols)
        _stack(axx, 1, v0, [a.banzhaf[s][f] for f in a.faults], cols)
        axx.axhline(v0, color="k", lw=0.8, ls=":")
        axx.axhline(v1, color="k", lw=0.8, ls="--")
        axx.set_xticks([0, 1], ["Shapley", "Banzhaf"])
        axx.set_title(s, fontsize=10)
        axx.grid(axis="y", alpha=0.3)
        lo = min(v0, v1, *(v0 + a.banzhaf[s][f] for f in a.faults))
        hi = max(v0, v1, v0 + sum(max(0.0, a.banzhaf[s][f]) for f in a.faults))
        pad = 0.08 * (hi - lo or 1.0)
        axx.set_ylim(lo - pad, hi + pad)
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in cols]
    if new:
        fig.legend(handles, list(a.faults), loc="center right", fontsize=8)
        fig.suptitle(f"{a.scenario}: attribution from no fault (dotted) to all (dashed)")
        fig.tight_layout(rect=(0, 0, 0.88, 1))
    else:
        axes[-1].legend(handles, list(a.faults), loc="best", fontsize=8)
    return fig


def time_plot(a: Any, *, ax: Any = None) -> Any:
    """Each fault's share per window (stacked bars) and accrued over time, with the points of
    no return (vertical lines)."""
    ot = a.over_time
    if ot is None:
        raise ValueError("no attribution over time: attribute with windows=True")
    colours = _colours()
    edges = np.array(ot.edges)
    mid, width = (edges[:-1] + edges[1:]) / 2, np.diff(edges) * 0.8
    fig, axes, new = axes_for(2, ax, (9, 6.5))
    up = np.zeros(len(mid))
    down = np.zeros(len(mid))
    for i, f in enumerate(ot.faults):
        v = np.array([s[f] for s in ot.shares])
        pos, neg = np.where(v > 0, v, 0.0), np.where(v < 0, v, 0.0)
        c = colours[i % 10]
        axes[0].bar(mid, pos, width, bottom=up, color=c, label=f)
        axes[0].bar(mid, neg, width, bottom=down, color=c)
        up += pos
        down += neg
    axes[0].set_ylabel(f"share of the window's\nincrement of {ot.score}")
    axes[0].legend(fontsize=8)
    cum = ot.cumulative()
    for i, f in enumerate(ot.faults):
        axes[1].step(
            edges, np.concatenate([[0.0], cum[:, i]]), where="post", color=colours[i % 10], label=f
        )
    axes[1].set_ylabel(f"{ot.score} accrued\nabove the healthy world")
    axes[1].set_xlabel("time [s]")
    for (f, ev), rt in (a.removal_times or {}).items():
        c = colours[ot.faults.index(f) % 10] if f in ot.faults else "0.3"
        for axx in axes:
            axx.axvline(rt.latest_s, color=c, ls="--", lw=1)
        axes[1].annotate(
            f"{f}: repair by {rt.latest_s:.0f} s\nprevents {ev.replace('_', ' ')}",
            (rt.latest_s, axes[1].get_ylim()[1]),
            fontsize=7,
            va="top",
            ha="right",
        )
    for axx in axes:
        axx.grid(alpha=0.3)
    if new:
        fig.suptitle(f"{a.scenario}: responsibility over time ({ot.score})")
        fig.tight_layout()
    return fig


def reported_hidden(est: Any) -> list[str]:
    """The hidden states a summary reports: those the plant declares (``estimation.report``),
    else every one the estimate has."""
    names = [n for n in est.plant.estimation.report if n in est.hidden]
    return names or list(est.hidden)


def hidden_shown(est: Any, name: str) -> tuple[float, str]:
    """(offset subtracted, unit) a hidden state is shown in: a temperature in degC."""
    unit = {s.name: s.unit for s in est.plant.states}.get(name, "")
    return (ZERO_C, "degC") if unit == "K" else (0.0, unit)


#: residuals shown in a finer unit
_FINER = {"V": (1e3, "mV"), "A": (1e3, "mA"), "m": (1e3, "mm")}


def fit_plot(est: Any, truth: Any = None, *, ax: Any = None) -> Any:
    """Measured vs model bin means per channel (left) with their residuals (right), and the
    hidden states' estimates with their 95 % band (``truth`` = (t, values as shown: degC for
    a temperature) of the first reported hidden state adds it and the estimate's error);
    ``ax``: ``2 * (channels + 1)`` Axes, row by row."""
    from matplotlib.figure import Figure

    chans = list(est.series)
    rows = len(chans) + 1
    if ax is None:
        fig = Figure(figsize=(11, 2.1 * rows))
        axes = fig.subplots(rows, 2, sharex=True, squeeze=False)
        new = True
    else:
        fig, flat, new = axes_for(2 * rows, ax, (11, 2.1 * rows))
        axes = np.array(flat, dtype=object).reshape(rows, 2)
    t = est.hidden_t + 0.5 * est.bin_width
    units = {s.name: s.unit for s in est.plant.sensors}
    for row, c in enumerate(chans):
        meas, model = est.series[c]
        a = axes[row, 0]
        a.plot(t, meas, ".", ms=2, color="0.5", label="measured (bin mean)")
        a.plot(t, model, "-", lw=1, color="C0", label="model")
        a.set_ylabel(f"{c} [{units.get(c, '')}]")
        a.legend(loc="best", fontsize=7)
        k, unit = _FINER.get(units.get(c, ""), (1.0, units.get(c, "")))
        a = axes[row, 1]
        a.plot(t, (meas - model) * k, ".", ms=2, color="C0")
        a.axhline(0.0, color="0.3", lw=0.6)
        a.set_ylabel(f"{c} residual [{unit}]")
        a.set_title(f"normalised RMS {est.fit.get(c, float('nan')):.3g}", fontsize=8)
    a = axes[-1, 0]
    hidden = list(est.hidden)
    shown_units = set()
    for j, name in enumerate(hidden):
        arr = est.hidden[name]
        off, unit = hidden_shown(est, name)
        shown_units.add(unit)
        colour = f"C{3 - j % 4}"
        a.fill_between(t, arr[0] - off, arr[2] - off, color=colour, alpha=0.3, lw=0)
        a.plot(t, arr[1] - off, color=colour, lw=1, label=f"{name} estimate (95 % band)")
    a.set_ylabel(f"hidden [{', '.join(sorted(shown_units))}]" if hidden else "no hidden state")
    a.set_xlabel("t [s]")
    a2 = axes[-1, 1]
    first = reported_hidden(est)[0] if hidden else None
    if first is not None:
        off, unit = hidden_shown(est, first)
        diff_unit = "K" if unit == "degC" else unit
        tw = est.hidden[first]
        if truth is not None:
            tt, tv = truth
            a.plot(tt, tv, "k--", lw=0.8, label=f"true {first}")
            a2.fill_between(t, tw[0] - off - tv, tw[2] - off - tv, color="C3", alpha=0.3, lw=0)
            a2.plot(t, tw[1] - off - tv, color="C3", lw=1)
            a2.axhline(0.0, color="0.3", lw=0.6)
            a2.set_ylabel(f"{first} estimate - truth [{diff_unit}]")
        else:
            a2.plot(t, tw[2] - tw[0], color="C3", lw=1)
            a2.set_ylabel(f"{first} band width [{diff_unit}]")
    a2.set_xlabel("t [s]")
    if hidden:
        a.legend(loc="best", fontsize=7)
    if new:
        what = (
            "reduced model" if getattr(est, "method", "reduced") == "reduced" else "plant's model"
        )
        fig.suptitle(f"fit of the {what} to the log")
        fig.tight_layout()
    return fig
