"""Rendering an estimate from a log: terminal lines, JSON/CSV files and the fit figure."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

ZERO_C = 273.15


def _g(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.5g}"


def estimate_lines(est: Any) -> list[str]:
    """A short human summary of an estimate (parameters, faults, fit, adequacy)."""
    lines = ["estimate from the log (effective values of the factual plant):"]
    for name, p in est.parameters.items():
        rel = p.sd / abs(p.estimate) if p.estimate else math.nan
        lines.append(
            f"  {name:<9} {_g(p.estimate):>11} +- {_g(p.sd):<10} ({100 * rel:.2g} %,"
            f" {p.determined_by})"
        )
    lines.append("candidate faults (magnitude = effective vs healthy value):")
    for fid, f in est.faults.items():
        state = "active" if f.active else "INACTIVE"
        lines.append(
            f"  {fid:<5} {_g(f.magnitude):>11} +- {_g(f.sd):<10} {state}, determined by"
            f" {f.determined_by} (effective {_g(f.effective)}, healthy {_g(f.healthy)})"
        )
    fit = ", ".join(f"{k} {v:.3g}" for k, v in est.fit.items())
    ok = "adequate" if est.adequate else "NOT ADEQUATE"
    lines.append(f"fit (normalised RMS residual per channel): {fit} -> {ok}")
    for name in _reported(est):
        arr = est.hidden[name]
        off, unit = _shown(est, name)
        j = int(arr[1].argmax())
        lines.append(
            f"estimated peak {name} {arr[1, j] - off:.4g} {unit} (95 % band"
            f" {arr[0, j] - off:.4g} .. {arr[2, j] - off:.4g}) at t = {est.hidden_t[j]:.0f} s"
        )
    for n in est.notes:
        lines.append(f"note: {n}")
    return lines


def _reported(est: Any) -> list[str]:
    """The hidden states a summary reports: those the plant declares (``estimation.report``),
    else every one the estimate has."""
    names = [n for n in est.plant.estimation.report if n in est.hidden]
    return names or list(est.hidden)


def _shown(est: Any, name: str) -> tuple[float, str]:
    """(offset subtracted, unit) a hidden state is shown in: a temperature in degC."""
    unit = {s.name: s.unit for s in est.plant.states}.get(name, "")
    return (ZERO_C, "degC") if unit == "K" else (0.0, unit)


#: residuals shown in a finer unit
_FINER = {"V": (1e3, "mV"), "A": (1e3, "mA"), "m": (1e3, "mm")}


def fit_figure(est: Any, path: Path, truth: Any = None) -> Path:
    """Measured vs model bin means per channel (left) with their residuals (right), and the
    hidden states' estimates with their 95 % band (``truth`` = (t, values as shown: degC for a
    temperature) of the first reported hidden state adds it and the estimate's error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chans = list(est.series)
    rows = len(chans) + 1
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.1 * rows), sharex=True)
    t = est.hidden_t + 0.5 * est.bin_width
    units = {s.name: s.unit for s in est.plant.sensors}
    for row, c in enumerate(chans):
        meas, model = est.series[c]
        ax = axes[row, 0]
        ax.plot(t, meas, ".", ms=2, color="0.5", label="measured (bin mean)")
        ax.plot(t, model, "-", lw=1, color="C0", label="model")
        ax.set_ylabel(f"{c} [{units.get(c, '')}]")
        ax.legend(loc="best", fontsize=7)
        k, unit = _FINER.get(units.get(c, ""), (1.0, units.get(c, "")))
        ax = axes[row, 1]
        ax.plot(t, (meas - model) * k, ".", ms=2, color="C0")
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_ylabel(f"{c} residual [{unit}]")
        ax.set_title(f"normalised RMS {est.fit.get(c, float('nan')):.3g}", fontsize=8)
    ax = axes[-1, 0]
    hidden = list(est.hidden)
    units_shown = set()
    for j, name in enumerate(hidden):
        arr = est.hidden[name]
        off, unit = _shown(est, name)
        units_shown.add(unit)
        colour = f"C{3 - j % 4}"
        ax.fill_between(t, arr[0] - off, arr[2] - off, color=colour, alpha=0.3, lw=0)
        ax.plot(t, arr[1] - off, color=colour, lw=1, label=f"{name} estimate (95 % band)")
    ax.set_ylabel(f"hidden [{', '.join(sorted(units_shown))}]" if hidden else "no hidden state")
    ax.set_xlabel("t [s]")
    ax2 = axes[-1, 1]
    first = _reported(est)[0] if est.hidden else None
    if first is not None:
        off, unit = _shown(est, first)
        tw = est.hidden[first]
        if truth is not None:
            tt, tv = truth
            ax.plot(tt, tv, "k--", lw=0.8, label=f"true {first}")
            ax2.fill_between(t, tw[0] - off - tv, tw[2] - off - tv, color="C3", alpha=0.3, lw=0)
            ax2.plot(t, tw[1] - off - tv, color="C3", lw=1)
            ax2.axhline(0.0, color="0.3", lw=0.6)
            ax2.set_ylabel(f"{first} estimate - truth [{'K' if unit == 'degC' else unit}]")
        else:
            ax2.plot(t, tw[2] - tw[0], color="C3", lw=1)
            ax2.set_ylabel(f"{first} band width [{'K' if unit == 'degC' else unit}]")
    ax2.set_xlabel("t [s]")
    if hidden:
        ax.legend(loc="best", fontsize=7)
    what = "reduced model" if est.method == "reduced" else "plant's own model"
    fig.suptitle(f"fit of the {what} to the log")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_estimate(est: Any, out: Path) -> list[Path]:
    """estimate.json, hidden.csv (the hidden states over time with 95 % bands; a temperature
    in degC) and fit.png."""
    from counterfault.report.tables import to_json

    out.mkdir(parents=True, exist_ok=True)
    p1 = out / "estimate.json"
    p1.write_text(to_json(est.to_dict()) + "\n")
    p2 = out / "hidden.csv"
    est.hidden_frame().to_csv(p2, index=False)
    p3 = fit_figure(est, out / "fit.png")
    return [p1, p2, p3]
