"""Diagnosis from a log: is anything wrong (detection), which of the plant's faults and since
when (isolation over fault sets), and what the sensors cannot tell apart (isolability).

**Detection.**  The healthy plant (no fault) is fitted to the log with the existing estimator
(:func:`counterfault.abduction.estimate.abduce_problem`); the test statistic is the fit's
chi-square ``T = chi2_data + chi2_prior`` (squared normalised residuals of the bin means, plus
the squared prior residuals of the parameters it had to move: a fault the healthy fit absorbs
by a parameter far outside its tolerance shows there).  The threshold comes from
``calibration_logs`` healthy logs simulated in batched engine calls (the worlds are the batch
axis), each with the uncertain parameters drawn from their priors (uniform, nominal +-
tolerance) and its own noise, and fitted the same way.  With at least 100 of them the
threshold is their empirical 99 % quantile; with fewer, the 99 % quantile of a scaled
chi-square ``c chi2_nu`` matched to their mean and variance (and never below their largest),
and the output says which.

**Isolation.**  Every fault set up to ``max_faults`` among the plant's estimable faults is a
hypothesis ``H`` and is fitted with its faults as the candidates.  The evidence is a BIC (a
Laplace evidence with a unit-information size prior: each fault's size carries the
information of one datum):

    log p(log | H) = -(chi2_data + chi2_prior) / (2 s2 t) - |H| log(n_data) / 2
                     + log(2 Phi(m / sd))   for each sign-restricted fault

``s2`` the healthy logs' mean reduced chi-square where above 1 (the noise model's misfit, so
that a misfit common to every hypothesis does not turn into false certainty), ``t`` the
protocol's tempering (:attr:`Calibration.tempering`: the threshold over the regular chi2_1
bound, 1 where the healthy logs behave regularly; at one speed and one load the estimator's
healthy fit leaves chi-square that a fault's freedom takes, and the posterior must not call
that evidence), ``m`` and ``sd``
the estimated size and its sd (the half-normal size prior's truncation: a fault fitted with the
wrong sign is penalised).  The hypothesis prior is ``pi^|H| (1 - pi)^(n - |H|)`` with ``pi``
the per-fault prior probability; posteriors are normalised over the hypotheses fitted.

**Novelty.**  A hypothesis is adequate when its fit explains every channel
(``Estimate.adequate``); when the most probable one is not, the answer is "not explained by the
plant's faults", never the least bad fit.
"""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, TypeVar, cast

import numpy as np

from counterfault.abduction.problem import STRUCTURE_LIMIT, AbductionError, Estimate, Prior
from counterfault.scm.interventions import Fault

#: the design false-alarm rate of the detection threshold
FALSE_ALARM = 0.01
#: the share of posterior mass the credible set of hypotheses holds
CREDIBLE = 0.95
#: healthy logs the threshold is calibrated on by default
CALIBRATION_LOGS = 20
#: a hypothesis is adequate within this factor of the worst misfit the protocol's healthy
#: logs leave in their own healthy fits (Calibration.adequacy_limits)
ADEQUACY_MARGIN = 1.25
#: bytes of records one calibration engine call may hold (worlds are split beyond it)
CALIBRATION_BYTES = 1.5e9


_F = TypeVar("_F", bound=Callable[..., Any])
_T = TypeVar("_T")


class DiagnosisError(ValueError):
    """A diagnosis that cannot be made (bad arguments, a log too short, no estimator)."""


@dataclass(frozen=True)
class Detection:
    """Is anything wrong: the healthy fit's chi-square ``statistic`` against ``threshold``
    (calibrated on ``calibration`` healthy statistics to ``design_false_alarm_rate``), how
    it was set (``method``), and ``p_healthy`` the posterior of the empty hypothesis (the
    hypotheses' posteriors are conditioned on a fault being present once it is detected; this
    one is not)."""

    statistic: float
    threshold: float
    design_false_alarm_rate: float
    p_healthy: float
    calibration: tuple[float, ...]
    method: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "calibration", tuple(float(c) for c in self.calibration))
        if not 0.0 < self.design_false_alarm_rate < 1.0:
            raise ValueError(
                f"design_false_alarm_rate must be in (0, 1), got {self.design_false_alarm_rate}"
            )
        if not 0.0 <= self.p_healthy <= 1.0:
            raise ValueError(f"p_healthy must be in [0, 1], got {self.p_healthy}")

    @property
    def detected(self) -> bool:
        return self.statistic > self.threshold

    def to_dict(self) -> dict[str, Any]:
        return {
            "statistic": self.statistic,
            "threshold": self.threshold,
            "design_false_alarm_rate": self.design_false_alarm_rate,
            "p_healthy": self.p_healthy,
            "detected": self.detected,
            "calibration_logs": len(self.calibration),
            "calibration_max": max(self.calibration) if self.calibration else None,
            "method": self.method,
        }


@dataclass(frozen=True)
class Hypothesis:
    """One fault set: its posterior, log evidence, each fault's size (and sd) [fault unit], its
    onset [s] (and sd; None where the fault acts over the whole log), whether its fit explains
    the log, and the fit's worst normalised RMS residual."""

    faults: tuple[str, ...]
    posterior: float
    log_evidence: float
    sizes: Mapping[str, tuple[float, float]]
    onsets: Mapping[str, tuple[float, float] | None]
    adequate: bool
    worst_residual: float
    determined_by: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "faults", tuple(self.faults))
        for what in ("sizes", "onsets", "determined_by"):
            object.__setattr__(self, what, MappingProxyType(dict(getattr(self, what))))
        if not 0.0 <= self.posterior <= 1.0:
            raise ValueError(f"posterior must be in [0, 1], got {self.posterior}")

    @property
    def label(self) -> str:
        return "+".join(self.faults) if self.faults else "healthy"

    def to_dict(self) -> dict[str, Any]:
        return {
            "faults": list(self.faults),
            "posterior": self.posterior,
            "log_evidence": self.log_evidence,
            "sizes": {
                f: {"size": m, "sd": s, "determined_by": self.determined_by.get(f)}
                for f, (m, s) in self.sizes.items()
            },
            "onsets": {
                f: None if o is None else {"onset_s": o[0], "sd_s": o[1]}
                for f, o in self.onsets.items()
            },
            "adequate": self.adequate,
            "worst_residual": self.worst_residual,
        }


_HINT = ".to_dict(), .hypotheses, .marginals, .estimates"


@dataclass(frozen=True)
class Diagnosis:
    """What the log says is wrong with the plant (see the module docstring).

    ``hypotheses`` most probable first; ``marginals`` P(fault active | log) for every
    candidate; ``map`` the most probable fault set (None when not explained);
    ``credible_set`` the fewest hypotheses holding 95 % of the posterior; ``isolability``
    the structural classes, matrix and the notes on what cannot be told apart; ``explained``
    whether the most probable hypothesis explains the log; ``priors`` the priors stated;
    ``estimates`` each hypothesis' estimate (label -> Estimate; not in ``to_dict``).
    """

    scenario: str
    plant: str
    method: str
    detection: Detection
    hypotheses: tuple[Hypothesis, ...]
    marginals: Mapping[str, float]
    map: tuple[str, ...] | None
    credible_set: tuple[tuple[str, ...], ...]
    isolability: Mapping[str, Any]
    explained: bool
    priors: Mapping[str, Any]
    notes: tuple[str, ...] = ()
    seconds: float = 0.0
    estimates: Mapping[str, Estimate] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        for what in ("hypotheses", "credible_set", "notes"):
            object.__setattr__(self, what, tuple(getattr(self, what)))
        for what in ("marginals", "isolability", "priors", "estimates"):
            object.__setattr__(self, what, MappingProxyType(dict(getattr(self, what))))
        total = sum(h.posterior for h in self.hypotheses)
        if self.hypotheses and abs(total - 1.0) > 1e-6:
            raise ValueError(f"hypothesis posteriors must sum to 1, got {total}")
        if self.explained and self.map is None:
            raise ValueError("an explained diagnosis needs its most probable set (map)")

    def to_dict(self) -> dict[str, Any]:
        """The diagnosis as ``diagnosis.json`` holds it: ``detection``, ``hypotheses``,
        ``marginals``, ``map``, ``credible_set``, ``isolability``, ``explained``, and
        ``priors``, ``notes``, ``method``, ``wall_seconds`` beside them."""
        return {
            "detection": self.detection.to_dict(),
            "hypotheses": [h.to_dict() for h in self.hypotheses],
            "marginals": dict(self.marginals),
            "map": None if self.map is None else list(self.map),
            "credible_set": [list(h) for h in self.credible_set],
            "isolability": dict(self.isolability),
            "explained": self.explained,
            "priors": dict(self.priors),
            "notes": list(self.notes),
            "method": self.method,
            "wall_seconds": self.seconds,
        }

    def verdict(self) -> str:
        """The answer in one sentence."""
        d = self.detection
        det = (
            f"detection statistic {d.statistic:.4g} {'>' if d.detected else '<='} threshold"
            f" {d.threshold:.4g} (design false-alarm rate {d.design_false_alarm_rate:.0%})"
        )
        if not self.explained:
            return (
                f"not explained by the plant's faults: no hypothesis up to"
                f" {self.priors.get('max_faults')} faults fits the log ({det})"
            )
        if not self.map:
            return f"healthy, P = {self.detection.p_healthy:.3f} ({det})"
        p = self.hypotheses[0].posterior
        return f"most probable: {'+'.join(self.map)}, P = {p:.3f} ({det})"

    def lines(self, max_rows: int = 8) -> list[str]:
        """Terminal lines: the verdict, the top hypotheses, the marginals, the notes."""
        out = [self.verdict()]
        out.append("hypotheses (posterior, log evidence, sizes +- sd, onsets, adequate):")
        for h in self.hypotheses[:max_rows]:
            sizes = ", ".join(
                f"{f} {m:.4g} +- {s:.2g}"
                + (f" from {o[0]:.4g} +- {o[1]:.2g} s" if (o := h.onsets.get(f)) else "")
                for f, (m, s) in h.sizes.items()
            )
            ok = "adequate" if h.adequate else f"NOT adequate (worst {h.worst_residual:.3g})"
            out.append(f"  {h.posterior:7.4f}  {h.log_evidence:12.6g}  {h.label:<12} {sizes}  {ok}")
        if len(self.hypotheses) > max_rows:
            out.append(f"  ... {len(self.hypotheses) - max_rows} more")
        marg = ", ".join(f"{f} {p:.3f}" for f, p in self.marginals.items())
        out.append(f"P(fault active | log): {marg}")
        cs = "; ".join("+".join(h) or "healthy" for h in self.credible_set)
        out.append(f"{CREDIBLE:.0%} credible set: {cs}")
        out += [f"note: {n}" for n in self.notes]
        out += [f"isolability: {n}" for n in self.isolability.get("notes", [])]
        return out

    def _tables(self) -> list[Any]:
        from counterfault.display.text import Table, fmt_number

        rows = [
            [
                h.label,
                fmt_number(h.posterior),
                fmt_number(h.log_evidence),
                ", ".join(
                    f"{f} {fmt_number(m)} +- {fmt_number(s)}" for f, (m, s) in h.sizes.items()
                ),
                "yes" if h.adequate else "NO",
            ]
            for h in self.hypotheses
        ]
        notes = [self.verdict()] + list(self.notes)
        return [
            Table(["faults", "posterior", "log evidence", "sizes", "adequate"], rows, None, notes)
        ]

    def _header(self) -> str:
        return (
            f"Diagnosis of {self.plant} ({self.scenario}) from a log: {len(self.hypotheses)}"
            f" hypotheses, {'explained' if self.explained else 'NOT EXPLAINED'}"
            f" ({self.seconds:.1f} s)"
        )

    def __repr__(self) -> str:
        from counterfault.display.text import short_text

        return short_text(self._header(), self._tables(), _HINT)

    def _repr_html_(self) -> str:
        from counterfault.display.text import html_block

        return html_block(self._header(), self._tables(), _HINT)


# ------------------------------------------------------------------------------------------


def _estimable(case: Any, method: str) -> tuple[list[str], list[str], str]:
    """(faults the chosen estimator can size, faults it cannot, the method used)."""
    from counterfault.abduction.estimate import reduced_model

    plant = case.plant
    faults = [f.id for f in plant.faults]
    rm = reduced_model(plant)
    if method == "auto":
        method = "reduced" if rm is not None else "generic"
    if method == "reduced":
        if rm is None:
            raise DiagnosisError(
                f"method 'reduced': plant {plant.name!r} has no reduced model for estimation"
            )
        ok = set(rm.LINKS) | set(rm.ADDITIVE_FAULTS)
        return [f for f in faults if f in ok], [f for f in faults if f not in ok], method
    if method not in ("generic", "replay"):
        raise DiagnosisError(
            f"method must be 'auto', 'reduced', 'generic' or 'replay', got {method!r}"
        )
    return faults, [], method


def _guess(case: Any, fid: str) -> float:
    """A starting size: 5 % of the parameter the fault is relative to, else a small one."""
    fd = case.plant.fault(fid)
    if fd.relative_to:
        return 0.05 * abs(float(case.nominal[fd.relative_to]))
    return 1e-3


def _calibration_worlds(case: Any, tol: Mapping[str, float], n: int, seed: int) -> list[Any]:
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xD1A6]))
    base = dict(case.factual.parameters)
    worlds = []
    for j in range(n):
        params = dict(base)
        for p, t in sorted(tol.items()):
            if t > 0.0 and p in params:
                params[p] = Prior(float(case.nominal.get(p, params[p])), t).draw(rng)
        worlds.append(
            replace(case.factual, name=f"healthy{j}", parameters=params, faults=(), group=j)
        )
    return worlds


def calibration_logs(case: Any, tol: Mapping[str, float], n: int, rate: float) -> list[Any]:
    """``n`` healthy logs of ``case``'s test, parameters drawn from their priors, each with its
    own noise; simulated in batched engine calls (worlds the batch axis).

    The engine gives a batch a second thread only from 32 worlds (its chunks' false sharing),
    and the records of a long test cap a batch far below that (1200 s at 1 kHz: 6 worlds in
    1.5 GB), so the batches themselves run on threads of their own, one engine thread each:
    each is a whole number of vector widths, and those running at once hold no more records
    than one batch of ``chunk`` worlds would (rounded up to whole vectors).  A world's bits do
    not depend on its batch or lane, so the logs are the same either way."""
    import numba

    from counterfault.abduction.log import Log
    from counterfault.sim.codegen import vector_lanes
    from counterfault.sim.engine import simulate

    plant = case.plant
    worlds = _calibration_worlds(case, tol, n, case.seed)
    per_world = case.options.duration * rate * 8.0
    per_world *= len(plant.state_names) + len(plant.actuators) + 2 * len(plant.sensors) + 8
    chunk = max(1, int(CALIBRATION_BYTES / max(per_world, 1.0)))
    seeds = tuple(int(s) for s in np.random.SeedSequence([case.seed, 0xCA1]).generate_state(n))
    threads = max(1, min(numba.get_num_threads(), os.cpu_count() or 1))
    lanes = vector_lanes()
    if threads > 1 and n > lanes:
        piece = max(lanes, min(chunk // threads, -(-n // threads)) // lanes * lanes)
    else:
        threads, piece = 1, chunk
    starts = list(range(0, n, piece))

    def run(k: int) -> list[Any]:
        if threads > 1:
            numba.set_num_threads(1)  # this thread's setting: its batch runs on it alone
        ws = [replace(w, group=j) for j, w in enumerate(worlds[k : k + piece])]
        res = simulate(
            plant,
            ws,
            controller=case.controller,
            exogenous=case.exogenous,
            options=replace(case.options, record_rate=rate),
            sensors=case.sensors,
            seeds=seeds[k : k + piece],
            nominal=case.nominal,
        )
        return [Log.from_result(res, j) for j in range(len(ws))]

    if threads == 1 or len(starts) == 1:
        return [lg for k in starts for lg in run(k)]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads, "counterfault-calibration") as pool:
        return [lg for part in pool.map(run, starts) for lg in part]


def _log_rate(log: Any, plant: Any) -> float:
    rates = [c.rate for c in log.channels.values() if len(c) > 1]
    r = max(rates) if rates else max(s.rate for s in plant.sensors)
    return float(round(r, 6))


def _threshold(stats: Sequence[float], alpha: float, k: int) -> tuple[float, str]:
    """The detection threshold from healthy statistics; never below the Wilks-Bonferroni bound
    (each of ``k`` single-fault alternatives a chi-square with one degree of freedom)."""
    from scipy.stats import chi2

    s = np.asarray(stats, dtype=float)
    n = s.size
    bound = float(chi2.ppf(1.0 - alpha / max(k, 1), 1))
    wilks = (
        f"; never below {bound:.4g}, the chi2_1 quantile at {alpha:g}/{k} (Wilks' limit for"
        f" each of the {k} single-fault alternatives, Bonferroni over them)"
    )
    if n >= 100:
        thr = float(np.quantile(s, 1.0 - alpha))
        return max(
            thr, bound
        ), f"the empirical {1 - alpha:.0%} quantile of {n} healthy logs" + wilks
    m, v = float(np.mean(s)), float(np.var(s, ddof=1))
    v = max(v, 1e-12 * max(m * m, 1e-300))
    c, nu = v / (2.0 * m), 2.0 * m * m / v
    thr = max(float(c * chi2.ppf(1.0 - alpha, nu)), float(np.max(s)), bound)
    return thr, (
        f"the {1 - alpha:.0%} quantile of a scaled chi-square c chi2_nu (c = {c:.4g}, nu ="
        f" {nu:.4g}) matched to the mean and variance of {n} simulated healthy logs (parameters"
        f" drawn from their priors), and at least their largest ({np.max(s):.4g}); {n} logs"
        f" alone bound the false-alarm rate only to 1/{n + 1}" + wilks
    )


@dataclass(frozen=True)
class Calibration:
    """The detection threshold of one test protocol: ``statistics`` the healthy logs' GLR
    statistics (already divided by ``chi2_scale``), ``chi2_scale`` their mean reduced
    chi-square (at least 1), ``threshold`` and ``method`` how it was set, ``alternatives``
    the single-fault alternatives; ``nominal`` the healthy-value prior centres it was drawn
    around (a diagnosis refuses a calibration made for other ones); ``healthy_rms`` and
    ``healthy_structure`` the largest worst-channel normalised RMS residual and residual
    structure of the healthy fits to those logs (what the estimator leaves on this protocol
    without any fault: :meth:`adequacy_limits`)."""

    statistics: tuple[float, ...]
    chi2_scale: float
    threshold: float
    method: str
    false_alarm: float
    alternatives: tuple[str, ...]
    nominal: Mapping[str, float]
    healthy_rms: float = 0.0
    healthy_structure: float = 0.0
    #: what the protocol's healthy logs leave in the estimator's extra channels (the motor's
    #: sector-gate contrast per bin and its variance: ``Problem.protocol_offsets``)
    offsets: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    #: whether its fits estimated the onsets (a threshold for that freedom: higher)
    fit_onsets: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "offsets",
            MappingProxyType({k: tuple(float(x) for x in v) for k, v in self.offsets.items()}),
        )
        object.__setattr__(self, "statistics", tuple(float(v) for v in self.statistics))
        object.__setattr__(self, "alternatives", tuple(self.alternatives))
        object.__setattr__(self, "nominal", MappingProxyType(dict(self.nominal)))
        if not self.chi2_scale >= 1.0:
            raise ValueError(f"chi2_scale must be >= 1, got {self.chi2_scale}")

    @property
    def wilks_bound(self) -> float:
        """The chi2_1 quantile at false_alarm / k: the threshold of a regular model."""
        from scipy.stats import chi2

        return float(chi2.ppf(1.0 - self.false_alarm / max(len(self.alternatives), 1), 1))

    def adequacy_limits(self, rms: float, structure: float) -> tuple[float, float]:
        """The adequacy limits a hypothesis is judged by on this protocol: the given ones,
        raised to :data:`ADEQUACY_MARGIN` times what the healthy logs' own fits left (a misfit
        the estimator shows on every healthy log of the protocol is no novelty)."""
        return (
            max(rms, ADEQUACY_MARGIN * self.healthy_rms),
            max(structure, ADEQUACY_MARGIN * self.healthy_structure),
        )

    @property
    def tempering(self) -> float:
        """How much more chi-square a fault's extra freedom finds on this protocol's healthy
        logs than a regular model would: ``threshold / wilks_bound`` (at least 1).  The
        posterior divides every chi-square by it as well (a power posterior whose learning
        rate is calibrated so that the protocol's healthy logs cross the evidence for a single
        fault no more often than the detection threshold allows)."""
        return max(1.0, self.threshold / self.wilks_bound)


#: how far the healthy fit's chi-square may lie above the best single-fault fit's before it is
#: fitted again from that fit (a fault far beyond its detectable size gives 1e3-1e6 here, a
#: stuck healthy fit 1e9; the refit is kept only where it is better)
REFIT_GAP = 1000.0


def _total_chi2(e: Estimate) -> float:
    v = e.chi2 + e.prior_chi2
    return v if math.isfinite(v) else math.inf


class _Ctx:
    """What every fit of one diagnosis shares: the case, the priors, the estimator."""

    def __init__(
        self,
        case: Any,
        *,
        healthy_log: Any,
        method: str,
        fit_onsets: bool | None,
        tolerances: Mapping[str, float] | None,
        bin_width: float,
        adequacy_limit: float,
        progress: Callable[[int, int], None] | None = None,
        sensors: Sequence[str] | None = None,
    ) -> None:
        from counterfault.diagnosis.isolability import structural

        plant = self.plant = case.plant
        self.case = case
        n_bins = int(math.floor(case.options.duration / bin_width + 1e-9))
        if n_bins < 10:
            raise DiagnosisError(
                f"the test lasts {case.options.duration:g} s: {n_bins} bins of {bin_width:g} s;"
                " at least 10 are needed to fit and to calibrate the detection threshold"
            )
        self.cands, self.left_out, self.method = _estimable(case, method)
        all_sensors = [s.name for s in plant.sensors]
        self.sensors = list(all_sensors if sensors is None else sensors)
        bad = [s for s in self.sensors if s not in all_sensors]
        if bad:
            raise DiagnosisError(f"sensors {bad}: not sensors of {plant.name} ({all_sensors})")
        self.iso = structural(plant, self.sensors, count_mso=False)
        self.notes: list[str] = []
        # pruned by the structure: a fault no residual reacts to cannot be told from health
        undetectable = [f for f in self.cands if f in self.iso.undetectable]
        if undetectable:
            self.cands = [f for f in self.cands if f not in undetectable]
            self.notes.append(
                f"{', '.join(undetectable)}: structurally undetectable with the sensors"
                f" {self.sensors}: left out of the hypotheses (no log of this test can show them)"
            )
        if fit_onsets is None:
            # the reduced model estimates onsets too (fit_onsets=True), at about twice the
            # calibration's cost and with a higher threshold (the onset's freedom): not yet
            # its default
            fit_onsets = self.method in ("generic", "replay")
        self.fit_onsets = bool(fit_onsets)
        self.nominal = dict(case.nominal)
        self.tol = dict(tolerances or {})
        self.common = dict(
            duration=case.options.duration,
            t0=case.options.t0,
            seed=case.seed,
            dt=case.options.dt,
            bin_width=bin_width,
            adequacy_limit=adequacy_limit,
            # the hidden states' 95 % band is the 2.5-97.5 % range of posterior draws: 8 draws
            # give about a 70 % range (the in-model harness logs' T_w bands covered 62-89 % of
            # the bins); the reduced model's draws are thermal runs of microseconds, the generic
            # estimator's are simulated worlds
            band_samples=64 if self.method in ("auto", "reduced") else 16,
            protocol_offsets={},
            # the model forms are weighed for the reported hypothesis only (diagnose)
            model_forms=False,
        )
        self.profiles = case.exogenous.profiles(plant)
        self.healthy = replace(case.factual, faults=(), name="healthy")
        self.singles = [(f,) for f in self.cands]
        self.progress = progress
        self.done = 0
        self._ticking = threading.Lock()
        #: record each fit's numerical warnings (warnings.catch_warnings: process-wide, so
        #: not from threads; the calibration ignores them around its threads instead)
        self.capture_warnings = True
        self.total = 1
        self.warned: set[tuple[str, ...]] = set()
        #: the warm start each hypothesis' fit had (fit_all), so that it can be fitted again
        #: to the same values
        self.warm_of: dict[tuple[str, ...], Any] = {}
        if healthy_log is not None:
            ref = self.fit((), healthy_log)
            if not ref.adequate:
                raise DiagnosisError("healthy reference log: " + ref.inadequacy())
            for p, pe in ref.parameters.items():
                if pe.determined_by == "data" and pe.estimate != 0.0:
                    self.nominal[p] = pe.estimate
                    self.tol[p] = min(max(math.sqrt(3.0) * pe.sd / abs(pe.estimate), 1e-9), 0.5)
            self.notes.append(
                "healthy reference log fitted first: the parameters it determines are the"
                " healthy-value priors"
            )

    def tick(self) -> None:
        with self._ticking:  # the calibration's fits tick from threads
            self.done += 1
            if self.progress is not None:
                self.progress(min(self.done, self.total), self.total)

    def template(self, H: tuple[str, ...]) -> Any:
        o = self.case.options
        start = o.t0 + 0.5 * o.duration if self.fit_onsets else o.t0
        faults = tuple(Fault(f, _guess(self.case, f), start) for f in H)
        return replace(self.healthy, faults=faults)

    def fit(
        self,
        H: tuple[str, ...],
        lg: Any,
        cache: dict | None = None,
        warm: Any = None,
        **kw: Any,
    ) -> Estimate:
        import warnings

        if not self.capture_warnings:  # the calibration's threads (_calibrate)
            with np.errstate(all="ignore"):
                return self._fit(H, lg, cache, warm, **kw)
        # a wrong hypothesis is often a degenerate fit (a ridge, a diverged trial world):
        # its numerical warnings are expected, recorded and said in the notes, not raised
        with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
            warnings.simplefilter("always", RuntimeWarning)
            est = self._fit(H, lg, cache, warm, **kw)
        if any(issubclass(w.category, RuntimeWarning) for w in caught):
            self.warned.add(H)
        return est

    def _fit(
        self,
        H: tuple[str, ...],
        lg: Any,
        cache: dict | None = None,
        warm: Any = None,
        **kw: Any,
    ) -> Estimate:
        from counterfault.abduction.estimate import abduce_problem

        return abduce_problem(
            self.plant,
            self.template(H),
            self.nominal,
            self.profiles,
            self.case.sensors,
            lg,
            tolerances=self.tol,
            method=self.method,
            fit_onsets=H if self.fit_onsets else (),
            feature_cache=cache,
            warm_start=warm,
            **(self.common | kw),
        )

    def fit_all(
        self,
        lg: Any,
        sets: Sequence[tuple[str, ...]],
        failed: dict,
        cache: dict | None = None,
        warm_of: dict | None = None,
        **kw: Any,
    ) -> dict:
        """Fit every hypothesis of ``sets`` to ``lg`` (the healthy one first; its values start
        the others); ``warm_of`` records each one's warm start, ``kw`` go to every fit.
        Thread-safe for distinct logs (the calibration's)."""
        out: dict[tuple[str, ...], Estimate] = {}
        cache = {} if cache is None else cache  # the log's bin features, for all its fits
        warm_of = {} if warm_of is None else warm_of
        order = sorted(sets, key=len)  # the healthy fit first: it starts the others
        for H in order:
            try:
                # the healthy fit's parameters start every other hypothesis' reduced fit
                warm_of[H] = out.get(())
                out[H] = self.fit(H, lg, cache, out.get(()), **kw)
            except AbductionError as exc:
                if not H:
                    raise
                failed[H] = str(exc)
            self.tick()
        # the healthy plant is every hypothesis with its faults at zero, so its chi-square can
        # be no lower than theirs; where it is far higher (detection statistics of 2e9 on
        # healthy reversing logs: the healthy fit stuck from the closed-form start), it is fitted
        # again from the best single-fault fit and the better of the two is kept
        h = out.get(())
        singles = [e for H, e in out.items() if len(H) == 1]
        if h is not None and singles:
            best = min(singles, key=_total_chi2)
            if _total_chi2(h) - _total_chi2(best) > REFIT_GAP:
                try:
                    again = self.fit((), lg, cache, best, **kw)
                except AbductionError:
                    again = None
                if again is not None and _total_chi2(again) < _total_chi2(h):
                    out[()] = again
                    warm_of[()] = best
        return {H: out[H] for H in sets if H in out}

    def prior_tolerances(self) -> dict[str, float]:
        plant = self.plant
        tol = dict(plant.estimation.tolerances(plant))
        if self.method == "reduced":
            from counterfault.abduction.estimate import reduced_model

            rm = reduced_model(plant)
            tol = rm.tolerances()
        tol.update(self.tol)
        return tol


def _cost(e: Estimate) -> float:
    return float(e.chi2 + e.prior_chi2)


def _glr(fits: Mapping[tuple[str, ...], Estimate]) -> float:
    """The generalised likelihood ratio of the best single fault against health (the drop of
    the chi-square; 0 when no single fault was fitted)."""
    c1 = [_cost(e) for H, e in fits.items() if len(H) == 1]
    return max(0.0, _cost(fits[()]) - min(c1)) if c1 else 0.0


def _calibrate(ctx: _Ctx, n: int, rate: float, false_alarm: float) -> Calibration:
    if isinstance(n, bool) or not isinstance(n, int):
        raise DiagnosisError(f"calibration_logs must be an integer, got {n!r}")
    if n < 3:
        raise DiagnosisError(
            f"calibration_logs {n}: at least 3 simulated healthy logs are needed to set the"
            " detection threshold"
        )
    cal = calibration_logs(replace(ctx.case, nominal=ctx.nominal), ctx.prior_tolerances(), n, rate)
    ctx.tick()
    # the calibration reads the fits' chi-squares, never their hidden states' bands
    bands, ctx.common["band_samples"] = ctx.common["band_samples"], 0
    caches: list[dict] = [{} for _ in cal]  # each log's bin features, for both passes
    import warnings

    # the fits run on threads, where catch_warnings cannot record per fit: a calibration's
    # numerical warnings are expected (as a wrong hypothesis'), and none is this log's
    ctx.capture_warnings = False
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return _calibrate_logs(ctx, cal, caches, false_alarm)
    finally:
        ctx.capture_warnings = True
        ctx.common["band_samples"] = bands


def _calibrate_logs(
    ctx: _Ctx, cal: list[Any], caches: list[dict], false_alarm: float
) -> Calibration:
    """The threshold from the calibration's healthy logs ``cal`` (each one's fits on a thread
    of its own: see :func:`_on_threads`)."""
    offsets, loo = _protocol_offsets(ctx, cal, caches)

    def judge(j: int) -> tuple[float, ...]:
        # each log judged with the offsets of the others (leave one out): its own noise is
        # not in the offset it is judged against, as it is not for a log to be diagnosed
        fits = ctx.fit_all(
            cal[j], [(), *ctx.singles], {}, caches[j], protocol_offsets=loo[j] if loo else {}
        )
        caches[j] = {}
        h = fits[()]
        return (
            _glr(fits),
            h.chi2 / max(h.n_data, 1),
            max(h.fit.values(), default=0.0),
            max((v for v in h.structure.values() if math.isfinite(v)), default=0.0),
        )

    raw, s2s, rms, shape = (list(c) for c in zip(*_on_threads(judge, len(cal)), strict=True))
    cal.clear()  # the logs' memory, before the threshold's
    s2 = max(1.0, float(np.mean(s2s)))
    stats = [r / s2 for r in raw]
    thr, how = _threshold(stats, false_alarm, len(ctx.singles))
    return Calibration(
        stats,
        s2,
        thr,
        how,
        false_alarm,
        tuple(f for (f,) in ctx.singles),
        ctx.nominal,
        float(max(rms)),
        float(max(shape)),
        offsets,
        ctx.fit_onsets,
    )


def _protocol_offsets(
    ctx: _Ctx, logs: Sequence[Any], caches: Sequence[dict]
) -> tuple[dict, list[dict]]:
    """What the healthy fits of the calibration logs leave in the estimator's extra channels
    (``Estimate.patterns``; the motor's sector-gate contrast, measured only with a sector
    candidate), averaged per bin: the offsets with the variance of their mean, and for each
    log those of the others.  Empty where the estimator has no such channel."""
    from counterfault.abduction.estimate import reduced_model

    rm = reduced_model(ctx.plant)
    sector = set(getattr(rm, "SECTOR_FAULTS", ())) & set(ctx.cands) if rm is not None else set()
    if ctx.method not in ("auto", "reduced") or not sector or len(logs) < 3:
        return {}, []

    def pattern(j: int) -> np.ndarray | None:
        try:  # sector features, no channel yet
            e = ctx.fit((), logs[j], caches[j], protocol_offsets={"gate": None})
            return np.asarray(e.patterns["gate"], dtype=float)
        except (AbductionError, KeyError):
            return None

    pats = _on_threads(pattern, len(logs))
    if any(p is None for p in pats):
        return {}, []
    P = np.vstack(pats)
    n = P.shape[0]

    def summary(rows: np.ndarray) -> dict[str, tuple[float, ...]]:
        k = np.sum(np.isfinite(rows), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.nansum(rows, axis=0) / k
            var = np.nansum((rows - m) ** 2, axis=0) / np.maximum(k - 1, 1) / k
        ok = k >= 2
        return {
            "gate": tuple(np.where(ok, m, np.nan)),
            "gate_var": tuple(np.where(ok, var, np.nan)),
        }

    return summary(P), [summary(np.delete(P, j, axis=0)) for j in range(n)]


def _fit_threads() -> int:
    """Threads for the calibration's fits: as many as the engine may use."""
    import numba

    return max(1, min(numba.get_num_threads(), os.cpu_count() or 1))


def _on_threads(fn: Callable[[int], _T], n: int) -> list[_T]:
    """[fn(0), ..., fn(n - 1)] on :func:`_fit_threads` threads (the calibration's logs: their
    fits are independent, and the bin features and the thermal runs release the interpreter
    part of the time: 20 logs of 1200 s fitted in 8.8 s on two, 10.0 s on one, measured back
    to back); the results in order, the same as one thread's (tested)."""
    threads = min(_fit_threads(), n)
    if threads <= 1:
        return [fn(j) for j in range(n)]
    import numba

    def one(j: int) -> _T:
        # a fit that simulates (the generic estimator) steps its worlds on this thread alone:
        # numba's thread count is per thread, and the threads share the cores already
        numba.set_num_threads(1)
        return fn(j)

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads, "counterfault-calibration-fits") as pool:
        return list(pool.map(one, range(n)))


def _one_blas_thread(fn: _F) -> _F:
    """Run ``fn`` with one BLAS thread (:func:`counterfault.abduction.problem.one_blas_thread`:
    ``diagnose`` on the 1200 s overheating log took 210 s with two OpenBLAS threads spinning
    against each other on the shared 2-core machine, 78 s with one)."""
    import functools

    from counterfault.abduction.problem import one_blas_thread

    @functools.wraps(fn)
    def run(*args: Any, **kw: Any) -> Any:
        with one_blas_thread():
            return fn(*args, **kw)

    return cast(_F, run)


@_one_blas_thread
def calibrate(
    case: Any,
    *,
    calibration_logs_n: int = CALIBRATION_LOGS,
    rate: float,
    healthy_log: Any = None,
    sensors: Sequence[str] | None = None,
    method: str = "auto",
    fit_onsets: bool | None = None,
    tolerances: Mapping[str, float] | None = None,
    bin_width: float = 1.0,
    adequacy_limit: float = 3.0,
    false_alarm: float = FALSE_ALARM,
    calibration_cache: str | os.PathLike | None = None,
) -> Calibration:
    """The detection threshold of ``case``'s test from ``calibration_logs_n`` simulated healthy
    logs recorded at ``rate`` [Hz] (the rate of the logs it will judge); reusable by
    :func:`diagnose` for every log of that test (arguments as :func:`diagnose`)."""
    ctx = _Ctx(
        case,
        healthy_log=healthy_log,
        method=method,
        fit_onsets=fit_onsets,
        tolerances=tolerances,
        bin_width=bin_width,
        adequacy_limit=adequacy_limit,
        sensors=sensors,
    )
    return _cached_calibrate(ctx, calibration_logs_n, rate, false_alarm, calibration_cache)[0]


def _cached_calibrate(
    ctx: _Ctx, n: int, rate: float, false_alarm: float, folder: str | os.PathLike | None
) -> tuple[Calibration, str | None]:
    """:func:`_calibrate`, kept in ``folder`` (see
    :mod:`counterfault.diagnosis.calibration_cache`) when one is given; with a note saying
    whether it was reused or stored."""
    if folder is None:
        return _calibrate(ctx, n, rate, false_alarm), None
    from counterfault.diagnosis import calibration_cache as cc

    if isinstance(n, int) and not isinstance(n, bool) and n >= 3:
        k, desc = cc.key(ctx, n, rate, false_alarm)
        hit = cc.load(Path(folder), k)
        try:
            cal = None if hit is None else Calibration(**hit[0])
        except (TypeError, ValueError):  # a stored calibration that does not validate
            cal = None
        if cal is not None and hit is not None:
            ctx.done += n * (1 + len(ctx.cands))
            ctx.tick()
            return cal, (
                f"detection threshold reused from the calibration cache ({hit[1]}: {n} healthy"
                " logs of this test protocol, made earlier; delete the file to recalibrate)"
            )
    t0 = time.perf_counter()
    cal = _calibrate(ctx, n, rate, false_alarm)
    try:
        path = cc.store(Path(folder), k, desc, cal, time.perf_counter() - t0)
    except OSError as exc:  # a cache that cannot be written costs the next run time, not this one
        return cal, f"detection threshold calibrated; the calibration cache {folder}: {exc}"
    return cal, f"detection threshold calibrated and stored in the calibration cache ({path})"


@_one_blas_thread
def diagnose(
    case: Any,
    log: Any,
    *,
    max_faults: int = 2,
    healthy_log: Any = None,
    prior_probability: float = 0.01,
    calibration_logs_n: int = CALIBRATION_LOGS,
    calibration: Calibration | None = None,
    method: str = "auto",
    fit_onsets: bool | None = None,
    tolerances: Mapping[str, float] | None = None,
    bin_width: float = 1.0,
    adequacy_limit: float = 3.0,
    false_alarm: float = FALSE_ALARM,
    progress: Callable[[int, int], None] | None = None,
    sensors: Sequence[str] | None = None,
    calibration_cache: str | os.PathLike | None = None,
) -> Diagnosis:
    """Diagnose ``case``'s plant from ``log`` (see the module docstring).

    ``case``: the test protocol (its factual world's faults are ignored: every estimable fault
    of the plant is a candidate); ``max_faults``: the largest fault set tried;
    ``healthy_log``: a log of the same test while healthy (its fit becomes the healthy-value
    prior, as in :func:`counterfault.abduction.estimate.abduce`); ``prior_probability``: the
    prior probability of each fault; ``calibration_logs_n``: simulated healthy logs for the
    threshold, or ``calibration`` one made by :func:`calibrate` for this test; ``method``:
    the estimator ("auto": the plant's reduced model where it has one); ``fit_onsets``:
    estimate each fault's onset (default: where the estimator can, i.e. the generic one);
    ``sensors``: the sensors of the isolability analysis and of the structural pruning (a
    fault no residual of theirs reacts to is left out; default: the log's);
    ``calibration_cache``: a folder where the calibration of this test is kept and reused
    (:mod:`counterfault.diagnosis.calibration_cache`; None: calibrate every time).
    """

    t_start = time.perf_counter()
    plant = case.plant
    n_faults = len(plant.faults)
    if isinstance(max_faults, bool) or not isinstance(max_faults, int) or max_faults < 0:
        raise DiagnosisError(f"max_faults must be an integer >= 0, got {max_faults!r}")
    if max_faults > n_faults:
        raise DiagnosisError(
            f"max_faults {max_faults}: plant {plant.name!r} has only {n_faults} faults"
            f" ({', '.join(f.id for f in plant.faults)})"
        )
    if isinstance(prior_probability, bool) or not (
        isinstance(prior_probability, (int, float)) and 0.0 < prior_probability < 1.0
    ):
        raise DiagnosisError(f"prior_probability must be in (0, 1), got {prior_probability!r}")
    if sensors is None:
        sensors = [s.name for s in plant.sensors if s.name in log.channels]
    ctx = _Ctx(
        case,
        healthy_log=healthy_log,
        method=method,
        fit_onsets=fit_onsets,
        tolerances=tolerances,
        bin_width=bin_width,
        adequacy_limit=adequacy_limit,
        progress=progress,
        sensors=sensors,
    )
    cands, left_out, method, fit_onsets = ctx.cands, ctx.left_out, ctx.method, ctx.fit_onsets
    notes = ctx.notes
    hyps: list[tuple[str, ...]] = [()]
    for k in range(1, max_faults + 1):
        hyps += list(itertools.combinations(cands, k))
    sets = list(dict.fromkeys([*hyps, *ctx.singles]))
    ctx.total = len(sets) + (0 if calibration else 1 + calibration_logs_n * (1 + len(cands)))
    if calibration is None:
        calibration, cache_note = _cached_calibrate(
            ctx, calibration_logs_n, _log_rate(log, plant), false_alarm, calibration_cache
        )
        if cache_note:
            notes.append(cache_note)
    elif (
        dict(calibration.nominal) != ctx.nominal
        or calibration.alternatives != tuple(cands)
        or calibration.fit_onsets != fit_onsets
    ):
        raise DiagnosisError(
            "calibration: made for other healthy-value priors, candidates or onset fitting"
            " than this diagnosis (calibrate with the same case, healthy_log, method and"
            " fit_onsets)"
        )
    if calibration.offsets:
        ctx.common["protocol_offsets"] = {k: np.asarray(v) for k, v in calibration.offsets.items()}
        notes.append(
            "the sector-gate contrast of the voltage balance is fitted against the protocol's"
            " healthy one (measured on the calibration's healthy logs; at a constant speed a"
            " 1 kHz log samples fixed angles, and the loop's response to the encoder is locked"
            " to them)"
        )
    s2 = calibration.chi2_scale
    if s2 > 1.0:
        notes.append(
            f"the healthy logs' mean reduced chi-square is {s2:.3g}: every chi-square is divided"
            " by it (a misfit of the noise model common to all hypotheses is not evidence)"
        )
    temper = calibration.tempering
    if temper > 1.0:
        notes.append(
            f"on this protocol the healthy logs' detection statistics reach {temper:.3g} times"
            f" the regular chi2_1 bound ({calibration.threshold:.4g} against"
            f" {calibration.wilks_bound:.4g}): the estimator finds chi-square in a fault's extra"
            f" freedom even without one, so the posterior divides every chi-square by"
            f" {temper:.3g} as well (its evidence between hypotheses is that much weaker)"
        )

    failed: dict[tuple[str, ...], str] = {}
    ctx.warned = set()  # the calibration's fits are not this log's
    features: dict = {}  # the log's bin features, for all its fits
    results = ctx.fit_all(log, sets, failed, features, ctx.warm_of)
    lim_rms, lim_shape = calibration.adequacy_limits(adequacy_limit, STRUCTURE_LIMIT)
    if (lim_rms, lim_shape) != (adequacy_limit, STRUCTURE_LIMIT):
        results = {
            H: replace(e, adequacy_limit=lim_rms, structure_limit=lim_shape)
            for H, e in results.items()
        }
        notes.append(
            f"adequacy on this protocol: the healthy logs' own fits leave a worst normalised"
            f" RMS residual up to {calibration.healthy_rms:.3g} and a residual structure up to"
            f" {calibration.healthy_structure:.3g}; a hypothesis is judged against"
            f" {ADEQUACY_MARGIN:g} times those (RMS {lim_rms:.3g}, structure {lim_shape:.3g};"
            f" otherwise {adequacy_limit:g} and {STRUCTURE_LIMIT:g}): the estimator's misfit"
            " on every healthy log of this test is not novelty"
        )
    if failed:
        notes.append(
            f"{len(failed)} hypotheses could not be fitted and are left out: "
            + "; ".join(f"{'+'.join(H)}: {m}" for H, m in list(failed.items())[:3])
        )
    stat = _glr(results) / s2
    healthy_est = results[()]
    results = {H: e for H, e in results.items() if len(H) <= max_faults}

    from scipy.stats import norm

    logz: dict[tuple[str, ...], float] = {}
    lp = math.log(prior_probability)
    lq = math.log1p(-prior_probability)
    for H, e in results.items():
        n = max(e.n_data, 1)
        z = -0.5 * (e.chi2 + e.prior_chi2) / (s2 * temper) - 0.5 * len(H) * math.log(n)
        for f in H:
            fe = e.faults[f]
            if plant.fault(f).sign != "any":
                raw = _raw_magnitude(e, f)
                sd = fe.sd if (fe.sd > 0 and math.isfinite(fe.sd)) else abs(raw) + 1e-300
                z += math.log(2.0) + float(norm.logcdf(raw / sd))
        logz[H] = z
    lpost = {H: z + len(H) * lp + (n_faults - len(H)) * lq for H, z in logz.items()}
    mx = max(lpost.values())
    w = {H: math.exp(v - mx) for H, v in lpost.items()}
    tot = sum(w.values())
    post = {H: v / tot for H, v in w.items()}
    p_healthy = post.get((), 0.0)
    if stat > calibration.threshold and 0.0 < p_healthy < 1.0:
        # isolation after detection (log -> detection -> isolation): the detection test has
        # said that a fault is present, so the hypotheses are weighed given that; near the
        # detectable size the Occam factor of the per-fault prior can still favour the healthy
        # plant (FEF1 at 1.3x its MDS: healthy 0.61, FEF1 0.37), which would answer a
        # detection with "healthy"
        post = {H: (0.0 if not H else v / (1.0 - p_healthy)) for H, v in post.items()}
        notes.append(
            f"a fault is detected (statistic {stat:.4g} > threshold"
            f" {calibration.threshold:.4g}): the hypotheses are weighed given that a fault is"
            f" present; without the detection the healthy plant would have P = {p_healthy:.3g}"
            " (detection.p_healthy)"
        )
    order = sorted(post, key=lambda H: (-post[H], len(H), H))

    hyp_objs = []
    for H in order:
        e = results[H]
        hyp_objs.append(
            Hypothesis(
                faults=H,
                posterior=post[H],
                log_evidence=logz[H],
                sizes={f: (e.faults[f].magnitude, e.faults[f].sd) for f in H},
                onsets={
                    f: (
                        None
                        if e.faults[f].onset is None
                        else (e.faults[f].onset, e.faults[f].onset_sd)
                    )
                    for f in H
                },
                adequate=e.adequate,
                worst_residual=max(e.fit.values()) if e.fit else math.nan,
                determined_by={f: e.faults[f].determined_by for f in H},
            )
        )
    marginals = {f: float(sum(p for H, p in post.items() if f in H)) for f in cands}
    cred: list[tuple[str, ...]] = []
    acc = 0.0
    for H in order:
        cred.append(H)
        acc += post[H]
        if acc >= CREDIBLE - 1e-12:
            break
    best = order[0]
    explained = results[best].adequate
    if explained and not best and stat > calibration.threshold:
        # the healthy fit matches the data only with parameters far outside their tolerance
        explained = False
        notes.append(
            "a fault is detected, yet the healthy plant is the most probable of the hypotheses"
            f" tried (up to {max_faults} faults): it fits only with parameters far outside"
            " their tolerance; not explained by the hypotheses tried"
        )
    if not explained:
        notes.append(
            f"not explained by the plant's faults: the most probable hypothesis"
            f" ({'+'.join(best) or 'healthy'}) does not fit the log either ("
            + results[best].inadequacy()
            + ") The log may come from a fault outside the plant's model, a corrupted channel,"
            " another test protocol, or more faults than max_faults."
        )
    # the reported hypothesis fitted again as before (the same start: the same values), now
    # with the reduced model's model forms weighed for its hidden states' bands
    from counterfault.abduction.estimate import reduced_model

    rm = reduced_model(plant)
    if results[best].method == "reduced" and getattr(rm, "MODEL_FORMS", None):
        try:
            again = ctx.fit(
                best,
                log,
                features,
                ctx.warm_of.get(best),
                model_forms=True,
                adequacy_limit=results[best].adequacy_limit,
                structure_limit=results[best].structure_limit,
            )
        except AbductionError:
            again = None
        if again is not None:
            seen = set(results[best].notes)
            notes.extend(
                f"{'+'.join(best) or 'healthy'}: {nt}" for nt in again.notes if nt not in seen
            )
            results[best] = again
    warned = ["+".join(H) or "healthy" for H in results if H in ctx.warned]
    if warned:
        notes.append(
            f"{', '.join(warned)}: their fits met numerical trouble (an overflow or a covariance"
            " that is not positive definite: a direction the log does not determine); their"
            " sds may be infinite"
        )
    diverged = ["+".join(H) for H, e in results.items() if not e.chi2 < 1e20]
    if diverged:
        notes.append(
            f"{', '.join(diverged)}: the fit left the plant's physical range (a trial world"
            " diverged and its residuals were set to 1e12): these hypotheses are not supported,"
            " but their fit is no estimate either"
        )
    weak = [
        f for f in cands if (f,) in results and results[(f,)].faults[f].determined_by == "prior"
    ]
    if weak:
        notes.append(
            f"{', '.join(weak)}: each one's size rests on the healthy-value prior of the"
            " parameter it shifts (nominal +- tolerance): a fault inside that tolerance cannot"
            " be told from a healthy plant on this log, so a low P(active) is no evidence of"
            " absence; a healthy reference log (healthy_log, --healthy-log) narrows the prior"
        )
    if left_out:
        notes.append(
            f"{', '.join(left_out)}: not estimable by the {method} estimator, left out of the"
            " hypotheses (the generic estimator, method='generic' or --method generic, sizes"
            " every fault and estimates the onsets, at several times the cost)"
        )
    if not fit_onsets:
        notes.append(
            "onsets not estimated: each fault is taken to act over the whole log; a fault that"
            " began mid-log shows as a misfit (fit_onsets=True, --onsets, estimates each"
            " fault's onset)"
        )

    # isolability: structural, and what this diagnosis could not separate
    iso = ctx.iso
    iso_notes = list(iso.notes)
    for c in iso.classes:
        if len(c) > 1:
            inside = [f for f in c if marginals.get(f, 0.0) > 0.05]
            if inside:
                iso_notes.append(
                    f"{', '.join(inside)} in the structural class {'+'.join(c)}: no residual"
                    " test separates its members; the posterior split among them rests on"
                    " their time signatures in this log"
                )
    for i, a in enumerate(cred):
        for b in cred[i + 1 :]:
            if a and b and not (iso.hypotheses_isolable(a, b) or iso.hypotheses_isolable(b, a)):
                iso_notes.append(
                    f"{'+'.join(a)} and {'+'.join(b)} (both in the credible set) cannot be told"
                    " apart structurally with these sensors"
                )
    seen = set()
    for H in cred:
        for nt in results[H].notes:
            if ("act alike" in nt or "speed" in nt) and nt not in seen:
                seen.add(nt)
                iso_notes.append(f"{'+'.join(H) or 'healthy'}: {nt}")
    isolability = {
        "classes": [list(c) for c in iso.classes],
        "matrix": {
            fi: {fj: iso.matrix[i][j] for j, fj in enumerate(iso.faults)}
            for i, fi in enumerate(iso.faults)
        },
        "convention": iso.convention,
        "undetectable": list(iso.undetectable),
        "notes": iso_notes,
    }
    detection = Detection(
        statistic=stat,
        threshold=calibration.threshold,
        design_false_alarm_rate=calibration.false_alarm,
        p_healthy=p_healthy,
        calibration=calibration.statistics,
        method=(
            "statistic: the generalised likelihood ratio of the best single fault against the"
            " healthy plant (the drop of the fit's chi-square, normalised bin-mean residuals plus"
            f" prior residuals, {healthy_est.n_data} data); threshold: " + calibration.method
        ),
    )
    priors = {
        "fault_prior_probability": prior_probability,
        "hypothesis_prior": "pi^|H| (1 - pi)^(n - |H|), normalised over the hypotheses fitted",
        "size_prior": (
            "unit-information (BIC): each fault's size prior carries one datum's information;"
            " half-normal for a sign-restricted fault"
        ),
        "healthy_values": "uniform nominal +- tolerance (the estimator's priors)",
        "candidates": cands,
        "max_faults": max_faults,
        "chi2_scale": s2,
        "tempering": temper,
    }
    return Diagnosis(
        scenario=case.name,
        plant=plant.name,
        method=method,
        detection=detection,
        hypotheses=tuple(hyp_objs),
        marginals=marginals,
        map=best if explained else None,
        credible_set=tuple(cred),
        isolability=isolability,
        explained=explained,
        priors=priors,
        notes=tuple(notes),
        seconds=time.perf_counter() - t_start,
        estimates={"+".join(H) or "healthy": e for H, e in results.items()},
    )


def _raw_magnitude(e: Estimate, fid: str) -> float:
    """The fitted size before clipping at zero (a linked fault: (effective - healthy)/sign)."""
    fe = e.faults[fid]
    if fe.parameter is not None and fid in e._links:
        _, sign = e._links[fid]
        return (fe.effective - fe.healthy) / sign
    if fid in e.names:
        return float(e.x[e.names.index(fid)])
    return fe.magnitude
