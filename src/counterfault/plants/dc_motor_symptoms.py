"""The DC motor's symptoms: scores and events of the paper (§4.1-4.2, eqs. 14-18).

The motor's symptom set (:class:`MotorSymptoms`, the plant's ``symptoms``) implements
:class:`counterfault.symptoms.base.SymptomSet` from streamed reductions.

Scores use the *measurements* (measured angle error, measured current and voltage), as §4.1
asks; the winding temperature is not measured, so the thermal scores use the model's T_w and,
for consistency, the model's T_h (the peak of a 1 kHz series with 1 K noise would be biased up
by about five standard deviations).  The paper leaves J_track, J_I and J_sat loosely defined;
here (see docs/reproduction.md):

* J_track = mean of e_theta^2 over control ticks [rad^2], e_theta = ref - measured angle;
* J_I     = mean of i_meas^2 over the 10 kHz current samples [A^2] (what Table 2 implies);
* J_sat   = fraction of control ticks with |u_cmd| >= 0.98 u_max [1];
* J_thermal (eq. 15) on 1 kHz samples of T_w and T_h [K^2];
* J_angle (eq. 16) from R_theta = RMSE_in - RMSE_out and R_I = RMS_in - RMS_out, "in" meaning
  the measured angle lies in the diagnostic sector (eq. 14);
* J_total (eq. 17) = weighted sum; J_angle is left out when the angle symptom is not scored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from counterfault.sim.codegen import Reduction
from counterfault.symptoms.base import ComparisonPanel, Severity, StudyFigure
from counterfault.units import ZERO_C

#: The events a comparison can score, with the words the verdicts use.
EVENT_WORDS = {
    "winding_overheat": "winding overheating",
    "housing_overheat": "housing overheating",
    "angle_ripple": "the angle-synchronous ripple",
}


def scored_events(symptoms: Sequence[str]) -> tuple[str, ...]:
    """The events scored for ``symptoms`` (winding overheating always)."""
    out = ["winding_overheat"]
    if "housing" in symptoms:
        out.append("housing_overheat")
    if "angle" in symptoms:
        out.append("angle_ripple")
    return tuple(out)


_IN = "gate(theta_meas, diag_theta0, diag_delta) > 0.5"
_OUT = "gate(theta_meas, diag_theta0, diag_delta) < 0.5"

#: The reductions the kernel streams for the scores (a fixed set: one compiled kernel).
REDUCTIONS: tuple[Reduction, ...] = (
    Reduction("n_ctrl", "sum", "1.0", "control"),
    Reduction("e2", "sum", "err * err", "control"),
    Reduction("n_in", "sum", "1.0", "control", _IN),
    Reduction("e2_in", "sum", "err * err", "control", _IN),
    Reduction("n_sat", "sum", "1.0", "control", "abs(u_cmd) >= sat_level"),
    Reduction("Tw_max", "max", "T_w", "control"),
    Reduction("Th_max", "max", "T_h", "control"),
    Reduction("Th_meas_max", "max", "T_h_meas", "control"),
    Reduction("Tw_ex2", "sum", "max(T_w - Tw_lim, 0.0) ** 2", "control"),
    Reduction("Th_ex2", "sum", "max(T_h - Th_lim, 0.0) ** 2", "control"),
    Reduction("n_i", "sum", "1.0", "i"),
    Reduction("i2", "sum", "i_meas * i_meas", "i"),
    Reduction("n_i_in", "sum", "1.0", "i", _IN),
    Reduction("i2_in", "sum", "i_meas * i_meas", "i", _IN),
    Reduction("i_peak_in", "max", "abs(i_meas)", "i", _IN),
    Reduction("i_peak_out", "max", "abs(i_meas)", "i", _OUT),
    Reduction("n_u", "sum", "1.0", "u"),
    Reduction("u2", "sum", "u_meas * u_meas", "u"),
    Reduction("u_peak", "max", "abs(u_meas)", "u"),
)


@dataclass(frozen=True)
class ScoreSettings:
    """Thresholds [SI, limits in degC as the paper], weights and the diagnostic sector."""

    Tw_lim_C: float = 90.0
    Th_lim_C: float = 70.0
    R_theta_lim: float = 0.05
    R_I_lim: float = 0.75
    saturation_fraction: float = 0.98
    severity_dTw_C: float = 5.0
    u_max: float = 24.0
    diag_theta0: float = 0.0
    diag_delta: float = math.radians(15.0)
    angle: bool = True
    housing: bool = True
    w_track: float = 1.0
    w_current: float = 1.0
    w_saturation: float = 1.0
    w_thermal: float = 1.0
    w_angle: float = 1.0

    def symptom_params(self) -> dict[str, float]:
        return {
            "diag_theta0": self.diag_theta0,
            "diag_delta": self.diag_delta,
            "sat_level": self.saturation_fraction * self.u_max,
            "Tw_lim": self.Tw_lim_C + ZERO_C,
            "Th_lim": self.Th_lim_C + ZERO_C,
        }


def _sqrt_mean(s: float, n: float) -> float:
    return math.sqrt(s / n) if n > 0 else math.nan


def scores(red: Mapping[str, np.ndarray], w: int, st: ScoreSettings) -> dict[str, float]:
    """All scores of world ``w`` from the streamed reductions."""
    g = {k: float(v[w]) for k, v in red.items()}
    n, n_in = g["n_ctrl"], g["n_in"]
    rmse = _sqrt_mean(g["e2"], n)
    rmse_in = _sqrt_mean(g["e2_in"], n_in)
    rmse_out = _sqrt_mean(g["e2"] - g["e2_in"], n - n_in)
    rms_i = _sqrt_mean(g["i2"], g["n_i"])
    rms_in = _sqrt_mean(g["i2_in"], g["n_i_in"])
    rms_out = _sqrt_mean(g["i2"] - g["i2_in"], g["n_i"] - g["n_i_in"])
    r_theta = rmse_in - rmse_out if n_in > 0 else 0.0
    r_i = rms_in - rms_out if g["n_i_in"] > 0 else 0.0
    j_track = g["e2"] / n
    j_i = g["i2"] / g["n_i"]
    j_sat = g["n_sat"] / n
    j_thermal = g["Tw_ex2"] / n + 0.25 * g["Th_ex2"] / n
    j_angle = (max(0.0, r_theta) / st.R_theta_lim) ** 2 + (max(0.0, r_i) / st.R_I_lim) ** 2
    j_total = (
        st.w_track * j_track
        + st.w_current * j_i
        + st.w_saturation * j_sat
        + st.w_thermal * j_thermal
        + (st.w_angle * j_angle if st.angle else 0.0)
    )
    return {
        "max_Tw_C": g["Tw_max"] - ZERO_C,
        "max_Th_C": g["Th_max"] - ZERO_C,
        "max_Th_meas_C": g["Th_meas_max"] - ZERO_C,
        "rmse_theta": rmse,
        "rmse_theta_in": rmse_in,
        "rmse_theta_out": rmse_out,
        "R_theta": r_theta,
        "rms_current": rms_i,
        "rms_current_in": rms_in,
        "rms_current_out": rms_out,
        "R_I": r_i,
        # a peak over no sample is undefined (the streamed max starts at -inf)
        "peak_current_in": g["i_peak_in"] if g["n_i_in"] > 0 else math.nan,
        "peak_current_out": g["i_peak_out"] if g["n_i"] - g["n_i_in"] > 0 else math.nan,
        "rms_voltage": _sqrt_mean(g["u2"], g["n_u"]),
        "peak_voltage": g["u_peak"],
        "saturation_time": g["n_sat"] / n,
        "J_track": j_track,
        "J_I": j_i,
        "J_sat": j_sat,
        "J_thermal": j_thermal,
        "J_angle": j_angle if st.angle else 0.0,
        "J_total": j_total,
    }


def events(sc: Mapping[str, float], st: ScoreSettings) -> dict[str, bool]:
    """Winding overheating (eq. 18), housing overheating, angle ripple (§4.1)."""
    return {
        "winding_overheat": sc["max_Tw_C"] >= st.Tw_lim_C,
        "housing_overheat": sc["max_Th_C"] >= st.Th_lim_C,
        "angle_ripple": bool(
            st.angle and (sc["R_theta"] > st.R_theta_lim or sc["R_I"] > st.R_I_lim)
        ),
    }


#: The paper-style table: (column title, score key).
COLUMNS: list[tuple[str, str]] = [
    ("max T_w [degC]", "max_Tw_C"),
    ("max T_h [degC]", "max_Th_C"),
    ("RMSE_theta [rad]", "rmse_theta"),
    ("RMSE_theta,sec [rad]", "rmse_theta_in"),
    ("J_T", "J_thermal"),
    ("J_ang", "J_angle"),
    ("J_tot", "J_total"),
]


class MotorSymptoms:
    """The motor's symptom set: ``thermal`` (winding overheating, always scored), ``housing``
    (housing overheating) and ``angle`` (the angle-synchronous ripple)."""

    names = ("thermal", "housing", "angle")
    default = ("thermal", "angle")
    event_words = EVENT_WORDS
    headline = ("max_Tw_C", "max_Th_C", "rmse_theta")
    note = "T_w and T_h from the model (T_w is not measured)"
    #: the drops under removal a study reports: (column, score)
    study_drops = (("dTw_C", "max_Tw_C"),)

    def excess(self, event: str, sc: Mapping[str, float], st: ScoreSettings) -> float:
        """How far a world is past ``event``'s threshold (positive: it happens): the peak
        temperature minus its limit [K], or max(R_theta/R_theta_lim, R_I/R_I_lim) - 1."""
        if event == "winding_overheat":
            return sc["max_Tw_C"] - st.Tw_lim_C
        if event == "housing_overheat":
            return sc["max_Th_C"] - st.Th_lim_C
        return max(sc["R_theta"] / st.R_theta_lim, sc["R_I"] / st.R_I_lim) - 1.0

    def attribution_scores(self, events: Sequence[str]) -> tuple[str, ...]:
        """The scores an attribution shows (tables, figures), the first its default window
        score: the thermal ones, the housing and angle ones when their events are scored."""
        out = ["max_Tw_C"]
        if "housing_overheat" in events:
            out.append("max_Th_C")
        out.append("J_thermal")
        if "angle_ripple" in events:
            out.append("J_angle")
        out.append("J_total")
        return tuple(out)

    def study_scores(self, events: Sequence[str]) -> tuple[str, ...]:
        """The scores a study reports per world."""
        return ("max_Tw_C", "max_Th_C") + (("J_angle",) if "angle_ripple" in events else ())

    def study_figure(self, st: ScoreSettings, events: Sequence[str] = ()) -> StudyFigure:
        return StudyFigure(
            "max_Tw_C",
            "factual peak T_w [degC]",
            "dTw_C",
            "peak T_w drop without {} [K]",
            limit=(st.Tw_lim_C, f"T_w limit {st.Tw_lim_C:g} degC"),
            drop_line=(st.severity_dTw_C, f"severity {st.severity_dTw_C:g} K"),
        )

    def reason(
        self,
        event: str,
        label: str,
        fact: Any,
        b: Any,
        st: ScoreSettings,
        where: str,
        model: str,
    ) -> str:
        """Why "``label`` is necessary for ``event``" failed in one run of a study."""
        if event in ("winding_overheat", "housing_overheat"):
            wind = event == "winding_overheat"
            key, sym = ("max_Tw_C", "T_w") if wind else ("max_Th_C", "T_h")
            lim = st.Tw_lim_C if wind else st.Th_lim_C
            if not fact.events[event]:
                part = "" if wind else "'s housing"
                return (
                    f"{where}{part} did not overheat (peak {sym} {fact.scores[key]:.1f} degC"
                    f" < {lim:g} degC)"
                )
            return (
                f"removing {label}{model} did not prevent {EVENT_WORDS[event]} (peak"
                f" {sym} {fact.scores[key]:.1f} -> {b.scores[key]:.1f} degC, limit {lim:g}"
                " degC)"
            )
        fs, bs = fact.scores, b.scores
        if not fact.events[event]:
            return (
                f"{where} shows no angle-synchronous ripple (R_theta {fs['R_theta']:.3g} rad"
                f" <= {st.R_theta_lim:g}, R_I {fs['R_I']:.3g} A <= {st.R_I_lim:g})"
            )
        return (
            f"removing {label}{model} did not prevent the angle-synchronous ripple (R_theta"
            f" {fs['R_theta']:.3g} -> {bs['R_theta']:.3g} rad, limit {st.R_theta_lim:g};"
            f" R_I {fs['R_I']:.3g} -> {bs['R_I']:.3g} A, limit {st.R_I_lim:g})"
        )

    def settings(self, analysis: Mapping[str, Any], u_max: float) -> ScoreSettings:
        """Score settings from an [analysis] table; a table or key left out takes the
        default of :class:`ScoreSettings` (a Case built in Python may give none)."""
        d = ScoreSettings()
        th = {
            "Tw_lim_C": d.Tw_lim_C,
            "Th_lim_C": d.Th_lim_C,
            "R_theta_lim": d.R_theta_lim,
            "R_I_lim": d.R_I_lim,
            "saturation_fraction": d.saturation_fraction,
            "severity_dTw_C": d.severity_dTw_C,
        } | dict(analysis.get("thresholds") or {})
        w = {"track": d.w_track, "current": d.w_current, "saturation": d.w_saturation}
        w |= {"thermal": d.w_thermal, "angle": d.w_angle} | dict(analysis.get("weights") or {})
        sec = {"theta0": d.diag_theta0, "delta_deg": math.degrees(d.diag_delta)}
        sec |= dict(analysis.get("sector") or {})
        symptoms = analysis.get("symptoms") or self.default
        return ScoreSettings(
            Tw_lim_C=th["Tw_lim_C"],
            Th_lim_C=th["Th_lim_C"],
            R_theta_lim=th["R_theta_lim"],
            R_I_lim=th["R_I_lim"],
            saturation_fraction=th["saturation_fraction"],
            severity_dTw_C=th["severity_dTw_C"],
            u_max=u_max,
            diag_theta0=sec["theta0"],
            diag_delta=math.radians(sec["delta_deg"]),
            angle="angle" in symptoms,
            housing="housing" in symptoms,
            w_track=w["track"],
            w_current=w["current"],
            w_saturation=w["saturation"],
            w_thermal=w["thermal"],
            w_angle=w["angle"],
        )

    def reductions(self) -> tuple[Reduction, ...]:
        return REDUCTIONS

    def symptom_params(self, settings: ScoreSettings) -> dict[str, float]:
        return settings.symptom_params()

    def scored_events(self, symptoms: Sequence[str]) -> tuple[str, ...]:
        return scored_events(symptoms)

    def scores(
        self, red: Mapping[str, np.ndarray], w: int, settings: ScoreSettings, symptoms: Any = ()
    ) -> dict[str, float]:
        return scores(red, w, settings)

    def events(
        self, sc: Mapping[str, float], settings: ScoreSettings, symptoms: Any = ()
    ) -> dict[str, bool]:
        return events(sc, settings)

    def severity(
        self,
        event: str,
        factual: Mapping[str, float],
        removed: Mapping[str, float],
        settings: ScoreSettings,
    ) -> Severity:
        if event == "angle_ripple":
            value = factual["J_angle"] - removed["J_angle"]
            text = f"J_angle {factual['J_angle']:.3g} -> {removed['J_angle']:.3g}"
            return Severity(value, value > 0.0, text, f"{value:.3g} of J_angle")
        key = "max_Tw_C" if event == "winding_overheat" else "max_Th_C"
        sym = "T_w" if event == "winding_overheat" else "T_h"
        value = factual[key] - removed[key]
        text = f"peak {sym} {factual[key]:.1f} -> {removed[key]:.1f} degC"
        return Severity(value, value > settings.severity_dTw_C, text, f"{value:.1f} degC")

    def table_columns(self, symptoms: Sequence[str]) -> list[tuple[str, str]]:
        cols = list(COLUMNS)
        if "angle" not in symptoms:
            cols = [c for c in cols if c[1] not in ("rmse_theta_in", "J_angle")]
        return cols

    #: short column titles for an 80-column terminal
    short_titles = {
        "max_Tw_C": "Tw°C",
        "max_Th_C": "Th°C",
        "rmse_theta": "RMSEθ",
        "rmse_theta_in": "RMSEθsec",
        "J_thermal": "J_T",
        "J_angle": "J_ang",
        "J_total": "J_tot",
    }

    def table_events(self, symptoms: Sequence[str]) -> list[tuple[str, str, str]]:
        """(event, title, short title) of the table's event columns."""
        out = [("winding_overheat", "T_w event", "Tw ev")]
        if "angle" in symptoms:
            out.append(("angle_ripple", "angle event", "ang ev"))
        return out

    def panels(self, st: ScoreSettings, symptoms: Sequence[str]) -> tuple[ComparisonPanel, ...]:
        out = []
        if "angle" in symptoms:
            out.append(
                ComparisonPanel(
                    "tracking error [rad]",
                    "error",
                    sector=("theta_meas", st.diag_theta0, st.diag_delta),
                )
            )
        out.append(ComparisonPanel("current (measured) [A]", "i_meas"))
        out.append(
            ComparisonPanel(
                "winding temperature [degC]",
                "T_w",
                offset=ZERO_C,
                lines=((st.Tw_lim_C, f"T_w limit {st.Tw_lim_C:g} degC"),),
            )
        )
        return tuple(out)


SYMPTOMS = MotorSymptoms()
