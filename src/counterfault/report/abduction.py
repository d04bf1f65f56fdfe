"""Rendering an estimate from a log: terminal lines, JSON/CSV files and the fit figure."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any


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
    starts = {f.id: f.start for f in est.template.faults}
    t0 = float(est.hidden_t[0]) if len(est.hidden_t) else 0.0
    for fid, f in est.faults.items():
        state = "active" if f.active else "INACTIVE"
        when = ""
        if f.onset is not None:
            when = f", from {f.onset:.6g} +- {_g(f.onset_sd)} s (estimated)"
        elif starts.get(fid, t0) > t0:
            when = f", from {starts[fid]:.6g} s (given)"
        lines.append(
            f"  {fid:<5} {_g(f.magnitude):>11} +- {_g(f.sd):<10} {state}, determined by"
            f" {f.determined_by} (effective {_g(f.effective)}, healthy {_g(f.healthy)}){when}"
        )
    fit = ", ".join(f"{k} {v:.3g}" for k, v in est.fit.items())
    ok = "adequate" if est.adequate else "NOT ADEQUATE"
    lines.append(f"fit (normalised RMS residual per channel): {fit} -> {ok}")
    from counterfault.display.plots import hidden_shown, reported_hidden

    for name in reported_hidden(est):
        arr = est.hidden[name]
        off, unit = hidden_shown(est, name)
        j = int(arr[1].argmax())
        lines.append(
            f"estimated peak {name} {arr[1, j] - off:.4g} {unit} (95 % band"
            f" {arr[0, j] - off:.4g} .. {arr[2, j] - off:.4g}) at t = {est.hidden_t[j]:.0f} s"
        )
    for name, mf in est.model_forms.items():
        lines.append(
            f"model form {name} ({mf['description']}): P = {mf['probability']:.2g}, log Bayes"
            f" factor {mf['log_bayes_factor']:.3g} (the bands above mix it in by that weight)"
        )
    for n in est.notes:
        lines.append(f"note: {n}")
    return lines


def fit_figure(est: Any, path: Path, truth: Any = None) -> Path:
    """Measured vs model bin means per channel with their residuals, and the hidden states'
    estimates with their 95 % band (``truth`` = (t, values) of the first reported hidden state
    adds it), written to ``path`` (the figure itself: ``est.plot()``)."""
    from counterfault.display.plots import fit_plot, saved

    saved(fit_plot(est, truth), path, dpi=100)
    return Path(path)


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
