"""Quantitative isolability for one experiment: fault signatures in the measured channels,
whitened by the sensors' noise, minimum detectable sizes and pairwise distinguishability.

The Gaussian least-squares reading of Eriksson, Frisk, Krysander (Automatica 49(6) 2013):
with ``S_i`` the sensitivity of the measured channels to fault i (per unit of its magnitude,
each channel divided by its noise standard deviation), a fault of size ``a`` shifts the
whitened measurements by ``a S_i``; at false-alarm probability alpha and detection
probability beta it is detected from size ``sqrt(lambda) / ||S_i||`` with
``lambda = (z_{1-alpha/2} + z_beta)^2`` (24.03 for 1 % and 99 %).  Two faults are told apart
by ``min_b ||S_i a - S_j b||``: relative to ``||S_i a||`` this is ``sin`` of the angle between
the signatures, so telling fi from fj needs a size ``1 / sin`` times fi's minimum detectable
size.

The healthy parameters are not known to a diagnosis without a healthy reference log: it fits
them within their priors (nominal +- tolerance).  With ``P`` the priors' precision and ``I`` the
Fisher information of faults (f) and uncertain parameters (n), a fault's information is the
Schur complement ``I_ff - I_fn (I_nn + P)^-1 I_nf``; its minimum detectable size is taken from
that (``FaultSignature.mds``), the noise floor with every parameter known beside it
(``mds_known``).  A fault that a parameter mimics exactly (the motor's FEF4 enters only as
``k - FEF4``) is then detected only beyond ``sqrt(lambda)`` prior sd of that parameter.

How the signatures are measured: the experiment's healthy world and, per fault and per
uncertain parameter, worlds at one and two small steps (``step``, ``2 step``: a second-order
one-sided difference, since faults are often >= 0; a first-order one leaves an error of 1e-3
of the signature, far above what remains of a fault that a parameter mimics), all sharing the
scenario's inputs, controller and noise stream, are stepped together (in engine calls of
:data:`CHUNK_WORLDS` worlds for memory, each with the healthy world again, checked to be the
same bits); the difference of each sensor's signal (the true value the sensor reads, so the
encoder's quantum does not turn a 1e-6 rad difference into a random 6e-3 rad one) divided by
the step is the sensitivity.  The controlled sensor's
quantisation is switched off in this run for the same reason; it enters the noise instead
(``sigma_eff^2 = sigma^2 + quantum^2 / 12``).  Channels are averaged over bins of
``bin_seconds`` (default 1 s, as the estimator fits bin means); a bin mean of a sensor with
rate r has noise ``sigma_eff / sqrt(r B)``.  The bin means of the sensitivities are taken from
the records (stored at ``record_rate``, at most the fastest sensor's rate and low enough for
the memory budget), so a signal faster than the record rate (a sector gate at the rotation
frequency) is averaged by sampling, and in bin means a gated fault is seen through its mean
over a revolution.  This is the sensitivity of the closed loop: the actuator command moves
with the fault too, and its sensor is one of the channels (as it is for the estimator, whose
residual channels include the actuator's sensor).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from counterfault.responsibility.case import Case
from counterfault.scm.interventions import Fault
from counterfault.scm.model import Plant

#: Relative size of the finite-difference step (of the fault's reference scale).
STEP_FRACTION = 1e-3
#: A pair is called indistinguishable when telling it apart needs more than this many times
#: the minimum detectable size (sin of the angle below 1/WEAK_FACTOR).
WEAK_FACTOR = 10.0
#: Memory the records of the sensitivity run may take [bytes].
MEMORY_BUDGET = 256e6
#: Worlds per engine call of the sensitivity run (the memory budget sets its record rate).
CHUNK_WORLDS = 12
#: A modulating signal whose bin means vary by less than this (std / mean) counts as constant.
CONSTANT_SPREAD = 0.05


class QuantitativeError(ValueError):
    """A quantitative analysis that cannot be made (names the field and the value)."""


def detection_lambda(false_alarm: float, detection: float) -> float:
    """``(z_{1-alpha/2} + z_beta)^2``: the squared whitened shift detected with these rates."""
    from scipy.stats import norm

    for name, v in (("false_alarm", false_alarm), ("detection", detection)):
        if not (isinstance(v, (int, float)) and 0.0 < v < 1.0):
            raise QuantitativeError(f"{name} must be a probability in (0, 1), got {v!r}")
    return float((norm.ppf(1.0 - false_alarm / 2.0) + norm.ppf(detection)) ** 2)


def fault_step(plant: Plant, fault: str, parameters: Mapping[str, float]) -> tuple[float, str]:
    """The finite-difference magnitude of ``fault`` and the scale it was taken from.

    :data:`STEP_FRACTION` of: the parameter the fault is relative to; else the largest
    parameter in the fault's unit; else the noise of a sensor in that unit; else 1 SI unit.
    """
    fd = plant.fault(fault)
    if fd.relative_to:
        scale = abs(float(parameters[fd.relative_to]))
        return STEP_FRACTION * scale, f"{STEP_FRACTION:g} {fd.relative_to}"
    same = [abs(float(parameters[p.name])) for p in plant.parameters if p.unit == fd.unit]
    same = [v for v in same if v > 0]
    if same:
        return STEP_FRACTION * max(same), f"{STEP_FRACTION:g} of the largest {fd.unit} parameter"
    sens = [s.sigma for s in plant.sensors if s.unit == fd.unit and s.sigma > 0]
    if sens:
        return STEP_FRACTION * max(sens), f"{STEP_FRACTION:g} of a {fd.unit} sensor's sigma"
    return STEP_FRACTION, f"{STEP_FRACTION:g} {fd.unit}"


@dataclass(frozen=True)
class FaultSignature:
    """One fault's whitened signature: ``norm`` = ||S_i|| [1/fault unit], ``mds`` the minimum
    detectable size [fault unit] with the healthy parameters uncertain within their priors
    (inf when it leaves no trace or the priors absorb it), ``mds_relative`` the same as a
    fraction of the parameter it is relative to (None if none), ``channels`` the share of
    ||S_i||^2 each channel carries, ``step`` the finite-difference magnitude used,
    ``mds_known`` the noise floor (every parameter known exactly; equal to ``mds`` when no
    parameter is uncertain), ``nuisance`` the share of ||S_i||^2 the uncertain parameters
    can explain (0: none, 1: all)."""

    fault: str
    unit: str
    step: float
    norm: float
    mds: float
    mds_relative: float | None
    channels: Mapping[str, float]
    mds_known: float = math.nan
    nuisance: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", MappingProxyType(dict(self.channels)))
        if not self.step > 0 or not self.norm >= 0:
            raise ValueError(f"fault {self.fault}: step must be > 0 and norm >= 0")
        if math.isnan(self.mds_known):
            object.__setattr__(self, "mds_known", self.mds)
        if not 0.0 <= self.nuisance <= 1.0:
            raise ValueError(f"fault {self.fault}: nuisance share must be in [0, 1]")

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "step": self.step,
            "signature_norm": self.norm,
            "min_detectable_size": self.mds,
            "min_detectable_relative": self.mds_relative,
            "min_detectable_size_known_parameters": self.mds_known,
            "nuisance_share": self.nuisance,
            "channel_shares": dict(self.channels),
        }


@dataclass(frozen=True)
class PairDistinguishability:
    """Faults ``a`` and ``b``: ``cos`` of the angle between their signatures (|cos|, since the
    other fault's size is free in sign), ``relative`` = min_b ||S_a x - S_b y|| / ||S_a x|| =
    sin of the angle, ``size_a`` / ``size_b`` the size [fault unit] from which each is told
    from the other, ``distinguishable`` (within :data:`WEAK_FACTOR` of the minimum detectable
    size), ``reason`` in words when not: what the data tell, every parameter known.
    ``cos_priors`` is the angle once the uncertain parameters have explained what they can
    (the metric of the sizes with priors): faults beyond the priors' reach may be told apart
    by the priors where the data alone cannot (FMF1 and FMF2 at one speed)."""

    a: str
    b: str
    cos: float
    relative: float
    size_a: float
    size_b: float
    distinguishable: bool
    reason: str = ""
    cos_priors: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        return {
            "faults": [self.a, self.b],
            "cos_angle": self.cos,
            "distinguishability": self.relative,
            "isolation_size": {self.a: self.size_a, self.b: self.size_b},
            "distinguishable": self.distinguishable,
            "reason": self.reason,
            "cos_angle_with_priors": self.cos_priors,
        }


@dataclass(frozen=True)
class QuantitativeIsolability:
    """The quantitative part of an isolability analysis for one experiment.

    ``duration`` [s], ``bin_seconds`` [s], ``record_rate`` [Hz] of the sensitivity run;
    ``false_alarm`` and ``detection`` the design probabilities and ``lam`` their lambda;
    ``sigma`` the effective noise per channel [sensor unit]; ``faults`` one signature each
    (``onsets`` when each begins [s]);
    ``pairs`` every pair once; ``notes`` what the numbers rest on; ``priors`` the uncertain
    healthy parameters and the relative half-width of each one's uniform prior (the
    estimator's), which the sizes and the distinguishability carry; ``rates`` the rate [Hz]
    at which each channel's samples are counted (the log's, at most the sensor's own).
    """

    scenario: str
    duration: float
    bin_seconds: float
    record_rate: float
    false_alarm: float
    detection: float
    lam: float
    channels: tuple[str, ...]
    sigma: Mapping[str, float]
    faults: tuple[FaultSignature, ...]
    pairs: tuple[PairDistinguishability, ...]
    notes: tuple[str, ...] = ()
    weak_factor: float = WEAK_FACTOR
    priors: Mapping[str, float] = field(default_factory=dict)
    onsets: Mapping[str, float] = field(default_factory=dict)
    rates: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", MappingProxyType(dict(self.sigma)))
        object.__setattr__(self, "rates", MappingProxyType(dict(self.rates)))
        object.__setattr__(self, "priors", MappingProxyType(dict(self.priors)))
        object.__setattr__(self, "onsets", MappingProxyType(dict(self.onsets)))
        for what in ("channels", "faults", "pairs", "notes"):
            object.__setattr__(self, what, tuple(getattr(self, what)))

    def signature(self, fault: str) -> FaultSignature:
        for s in self.faults:
            if s.fault == fault:
                return s
        raise KeyError(fault)

    def pair(self, a: str, b: str) -> PairDistinguishability:
        for p in self.pairs:
            if {p.a, p.b} == {a, b}:
                return p
        raise KeyError((a, b))

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "duration": self.duration,
            "bin_seconds": self.bin_seconds,
            "record_rate": self.record_rate,
            "false_alarm_rate": self.false_alarm,
            "detection_rate": self.detection,
            "lambda": self.lam,
            "weak_factor": self.weak_factor,
            "channels": list(self.channels),
            "sigma": dict(self.sigma),
            "rates": dict(self.rates),
            "priors": dict(self.priors),
            "onsets": dict(self.onsets),
            "faults": {s.fault: s.to_dict() for s in self.faults},
            "pairs": [p.to_dict() for p in self.pairs],
            "notes": list(self.notes),
        }


def _modulating_states(plant: Plant, fault: str) -> set[str]:
    """States read by the fault's mechanism or by the mechanisms that read that variable
    (what the fault's effect is multiplied by, one step away)."""
    mech = plant.mechanisms()
    home = plant.fault(fault).mechanism
    states = set(plant.state_names)
    out = {n for n in mech[home].names if n in states}
    for v, ex in mech.items():
        if home in ex.names:
            out |= {n for n in ex.names if n in states and n != v}
    out.discard(home)
    return out


def _bin_means(
    time: np.ndarray,
    records: np.ndarray,
    worlds: Sequence[int],
    rows: Sequence[int],
    t0: float,
    b: float,
    nb: int,
    power: int = 1,
) -> np.ndarray:
    """Means of ``records[w, r, :] ** power`` over bins of ``b`` seconds from ``t0``, as a
    (worlds x rows x bins) array (samples after the start; a bin without a sample is NaN).
    One row at a time, so no copy of the records is made."""
    k = np.floor((time - t0) / b + 1e-9).astype(np.int64)
    keep = (time > t0 + 1e-12) & (k < nb)
    k = k[keep]
    counts = np.bincount(k, minlength=nb).astype(float)
    out = np.empty((len(worlds), len(rows), nb))
    for i, w in enumerate(worlds):
        for j, r in enumerate(rows):
            v = records[w, r, keep]
            out[i, j] = np.bincount(k, weights=v if power == 1 else v**power, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        return out / counts


def _log_rates(
    plant: Plant, used: Sequence[str], rates: float | Mapping[str, float] | None
) -> dict[str, float]:
    """The rate [Hz] the log holds each used sensor at: ``rates`` (one number, or per sensor),
    capped at the sensor's own rate; the sensor's own where not given."""
    own = {s: float(plant.sensor(s).rate) for s in used}
    if rates is None:
        return own
    if isinstance(rates, bool) or not isinstance(rates, (int, float, Mapping)):
        raise QuantitativeError(f"rates must be a number [Hz] or a map sensor -> Hz, got {rates!r}")
    if isinstance(rates, (int, float)) and not (math.isfinite(rates) and rates > 0):
        raise QuantitativeError(f"rates must be a rate > 0 Hz, got {rates!r}")
    given = {s: rates for s in used} if isinstance(rates, (int, float)) else dict(rates)
    names = [s.name for s in plant.sensors]
    bad = [s for s in given if s not in names]
    if bad:
        raise QuantitativeError(f"rates: {bad} are not sensors of {plant.name}: {names}")
    out = dict(own)
    for s, r in given.items():
        if isinstance(r, bool) or not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise QuantitativeError(f"rates.{s} must be a rate > 0 Hz, got {r!r}")
        if s in out:
            out[s] = min(own[s], float(r))
    return out


def analyse(
    case: Case,
    *,
    sensors: Sequence[str] | None = None,
    faults: Sequence[str] | None = None,
    bin_seconds: float = 1.0,
    false_alarm: float = 0.01,
    detection: float = 0.99,
    steps: Mapping[str, float] | None = None,
    structural_classes: Sequence[Sequence[str]] = (),
    memory_budget: float = MEMORY_BUDGET,
    priors: Mapping[str, float] | None = None,
    onsets: float | Mapping[str, float] | None = None,
    rates: float | Mapping[str, float] | None = None,
    progress: Any = None,
) -> QuantitativeIsolability:
    """The quantitative isolability of ``case``'s experiment (its reference, load, ambient,
    controller, sensors and duration), measured at the healthy plant with the case's
    parameters.  ``sensors`` default to all of the plant's; ``faults`` to all of its faults;
    ``steps`` override the finite-difference magnitudes [fault unit]; ``structural_classes``
    (from the structural part) give the reason for pairs that structure already merges.

    ``priors`` maps the uncertain healthy parameters to the relative half-width of their
    uniform priors (default: the plant's estimation priors, what a diagnosis without a healthy
    reference log fits; ``{}`` takes every parameter as known, the noise floor).  Each one's
    sensitivity is measured in the same engine calls; a fault's information is what remains
    after those parameters, weighted by their priors (Gaussian, sd = half-width / sqrt(3)),
    explain what they can: ``I_ff - I_fn (I_nn + P)^-1 I_nf``.

    ``onsets`` [s]: when each fault begins (one time for all, or per fault); default the
    case's own start for a fault the scenario lists, else the start of the run.  A fault that
    begins mid-run is told from a healthy parameter by its onset, so its size with priors can
    be far below that of the same fault present throughout.

    ``rates`` [Hz]: the rate at which the log holds each sensor (one number for all, or per
    sensor), at most the sensor's own; default each sensor's own rate.  A log kept at 1 kHz
    of a 10 kHz sensor has a tenth of its samples, so its sizes are sqrt(10) times larger
    where that channel carries the fault."""
    from counterfault.responsibility.analysis import simulate_comparison

    plant = case.plant
    lam = detection_lambda(false_alarm, detection)
    if not (isinstance(bin_seconds, (int, float)) and math.isfinite(bin_seconds)):
        raise QuantitativeError(f"bin_seconds must be a finite number > 0 s, got {bin_seconds!r}")
    if not bin_seconds > 0:
        raise QuantitativeError(f"bin_seconds must be > 0 s, got {bin_seconds!r}")
    names = [s.name for s in plant.sensors]
    used = list(names) if sensors is None else [str(s) for s in sensors]
    bad = [s for s in used if s not in names]
    if bad or not used:
        raise QuantitativeError(f"sensors: {bad or used} are not sensors of {plant.name}: {names}")
    flist = list(plant.fault_ids) if faults is None else [str(f) for f in faults]
    bad = [f for f in flist if f not in plant.fault_ids]
    if bad or not flist:
        raise QuantitativeError(f"faults: {bad} are not faults of {plant.name}: {plant.fault_ids}")
    starts = {f.id: f.start for f in case.factual.faults}
    if isinstance(onsets, (int, float)) and not isinstance(onsets, bool):
        starts.update({f: float(onsets) for f in flist})
    elif onsets is not None:
        bad = [f for f in onsets if f not in flist]
        if bad:
            raise QuantitativeError(f"onsets: {bad} are not analysed faults {flist}")
        starts.update({f: float(v) for f, v in onsets.items()})
    t_end = case.options.t0 + case.options.duration
    starts = {f: starts.get(f, case.options.t0) for f in flist}
    for f, t in starts.items():
        if not (math.isfinite(t) and case.options.t0 <= t < t_end):
            raise QuantitativeError(
                f"onsets.{f} must be a time within the run [{case.options.t0:g}, {t_end:g}) s,"
                f" got {t!r}"
            )
    steps = dict(steps or {})
    bad = [f for f in steps if f not in flist]
    if bad:
        raise QuantitativeError(f"steps: {bad} are not analysed faults {flist}")
    opts0 = case.options
    duration, dt = opts0.duration, opts0.dt
    if bin_seconds > duration:
        raise QuantitativeError(
            f"bin_seconds {bin_seconds:g} s is longer than the experiment ({duration:g} s)"
        )
    notes: list[str] = []
    # the actuator commands are known to the diagnoser (as in the structural part): each is a
    # channel, through its sensor where the plant has one
    act_sensor = {
        a: next((s.name for s in plant.sensors if s.signal == a), None) for a in plant.actuators
    }
    added = [s for s in act_sensor.values() if s is not None and s not in used]
    if added:
        notes.append(f"sensor(s) {added} of the actuator command(s) added: the commands are known")
    used = used + added
    log_rate = _log_rates(plant, used, rates)
    table = case.sensors.table(plant)
    sigma_eff: dict[str, float] = {}
    for k, s in enumerate(plant.sensors):
        if s.name in used:
            sig, q = float(table[k, 0]), float(table[k, 1])
            sigma_eff[s.name] = math.sqrt(sig * sig + q * q / 12.0)
            if not sigma_eff[s.name] > 0:
                raise QuantitativeError(
                    f"sensor {s.name}: no noise and no quantum (sigma 0): a noise-free channel"
                    " detects any fault of any size; nothing to whiten by"
                )
    healthy = case.factual.without([f.id for f in case.factual.faults], name="healthy")
    healthy = replace(healthy, removed=())
    if priors is None:
        priors = plant.estimation.tolerances(plant) if plant.estimation is not None else {}
    nuisance: dict[str, float] = {}  # parameter -> prior sd [its unit]
    for pname, tol in dict(priors).items():
        if pname not in plant.parameter_names:
            raise QuantitativeError(f"priors: {pname!r} is not a parameter of {plant.name}")
        if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and 0.0 <= tol < 1.0):
            raise QuantitativeError(
                f"priors.{pname} must be a relative half-width in [0, 1), got {tol!r}"
            )
        sd = abs(float(healthy.parameters[pname])) * float(tol) / math.sqrt(3.0)
        if sd > 0:
            nuisance[pname] = sd
    worlds = [healthy]
    used_steps: dict[str, float] = {}
    for f in flist:
        if f in steps:
            h = float(steps[f])
            if not (math.isfinite(h) and h != 0.0):
                raise QuantitativeError(f"steps.{f} must be a finite non-zero magnitude, got {h!r}")
        else:
            h, _ = fault_step(plant, f, healthy.parameters)
        used_steps[f] = h
        # two steps (h, 2h): a second-order one-sided difference (faults are often >= 0); a
        # fault that a parameter mimics leaves a remainder far below the first order's error
        for m in (1, 2):
            fault = Fault(f, m * h, start=starts[f])
            worlds.append(replace(healthy, name=f"step{m}:{f}", faults=(fault,)))
    p_steps = {pn: STEP_FRACTION * abs(float(healthy.parameters[pn])) for pn in nuisance}
    for pn, h in p_steps.items():
        for m in (1, 2):
            pars = dict(healthy.parameters)
            pars[pn] = pars[pn] + m * h
            worlds.append(replace(healthy, name=f"param{m}:{pn}", parameters=pars))
    # records: at most the fastest used sensor's rate, within the memory budget for a chunk of
    # worlds (the chunks share the case's seed, so their noise)
    n_channels = len(plant.state_names) + len(plant.actuators) + len(plant.sensors)
    fastest = max(plant.sensor(s).rate for s in used)
    chunk = min(len(worlds), CHUNK_WORLDS)
    afford = memory_budget / (chunk * n_channels * 8.0 * duration)
    rate = min(fastest, afford)
    n_steps = max(1, math.ceil(1.0 / (rate * dt) - 1e-9))
    rate = 1.0 / (n_steps * dt)
    if rate * bin_seconds < 4.0:
        raise QuantitativeError(
            f"bin_seconds {bin_seconds:g} s: the records of {len(worlds)} worlds over"
            f" {duration:g} s fit the memory budget only at {rate:.3g} Hz, fewer than 4 samples"
            " a bin; use longer bins"
        )
    sens_cfg = case.sensors
    ctl = plant.sensor(plant.controlled)
    if ctl.quantum > 0 and sens_cfg.encoder_counts != 0:
        sens_cfg = replace(sens_cfg, encoder_counts=0)
    opts = replace(opts0, record_rate=rate)
    # the case's own simulation path (its symptom reductions too: the same compiled kernel as
    # explain() and the studies, so no compile of its own)
    run_case = replace(case, sensors=sens_cfg)
    res = simulate_comparison(run_case, worlds[:chunk], options=opts, progress=progress)
    nb = math.ceil(duration / bin_seconds - 1e-9)
    edges = opts.t0 + bin_seconds * np.arange(nb + 1)
    edges[-1] = min(edges[-1], opts.t0 + duration)
    widths = np.diff(edges)
    channels, rows = [], []
    n_per_rows, sigma_rows = [], []
    for sname in used:
        sig = plant.sensor(sname).signal
        if sig not in res.channels:
            notes.append(f"sensor {sname} reads the exogenous input {sig}: no fault moves it")
            continue
        channels.append(sname)
        rows.append(res.channels.index(sig))
        n_per_rows.append(log_rate[sname] * widths)
        sigma_rows.append(sigma_eff[sname])
    control_rate = plant.sensor(plant.controlled).rate
    if isinstance(rates, (int, float)):
        control_rate = min(control_rate, float(rates))
    for a, sname in act_sensor.items():
        if sname is not None:
            continue
        # a command without a sensor: known exactly, but it carries the measurement noise the
        # controller feeds back; whiten it by that (the healthy command's spread in a bin)
        k = res.channels.index(a)
        m = _bin_means(res.time, res.records, [0], [k], opts.t0, bin_seconds, nb)
        m2 = _bin_means(res.time, res.records, [0], [k], opts.t0, bin_seconds, nb, power=2)
        spread = float(np.sqrt(np.nanmedian(np.maximum(m2 - m * m, 0.0))))
        if not spread > 0:
            notes.append(f"command {a}: no noise reaches it (no spread in a bin); left out")
            continue
        name = f"command:{a}"
        channels.append(name)
        rows.append(k)
        n_per_rows.append(control_rate * widths)
        sigma_rows.append(spread)
        sigma_eff[name] = spread
        notes.append(
            f"{name}: the actuator has no sensor; the command is whitened by the measurement"
            f" noise the controller feeds into it (its healthy spread in a bin, {spread:.3g}),"
            " its samples taken as independent"
        )
    if not channels:
        raise QuantitativeError("none of the sensors reads a signal that a fault can move")
    # worlds x channels x bins
    parts = [_bin_means(res.time, res.records, range(chunk), rows, opts.t0, bin_seconds, nb)]
    for k in range(chunk, len(worlds), chunk - 1):
        # each later chunk with the healthy world again: its bits must equal the first's
        more = simulate_comparison(run_case, [healthy, *worlds[k : k + chunk - 1]], options=opts)
        m = _bin_means(more.time, more.records, range(1 + len(worlds[k : k + chunk - 1])), rows,
                       opts.t0, bin_seconds, nb)  # fmt: skip
        if not np.array_equal(m[0], parts[0][0]):
            raise QuantitativeError(
                "the sensitivity run's chunks do not share their noise (the healthy world"
                " differs between engine calls); a larger CHUNK_WORLDS runs them in one"
            )
        parts.append(m[1:])
    means = np.concatenate(parts)
    if np.isnan(means).any():
        raise QuantitativeError("a bin holds no recorded sample; use longer bins")
    n_per = np.array(n_per_rows)
    weight = np.sqrt(n_per) / np.array(sigma_rows)[:, None]

    def derivative(k: int, h: float) -> np.ndarray:
        # f'(0) = (4 (f(h) - f(0)) - (f(2h) - f(0))) / (2 h) + O(h^2)
        d1, d2 = means[1 + 2 * k] - means[0], means[2 + 2 * k] - means[0]
        return (4.0 * d1 - d2) / (2.0 * h) * weight

    S = np.stack([derivative(k, used_steps[f]) for k, f in enumerate(flist)])
    # faults x channels x bins
    flat = S.reshape(len(flist), -1)
    norms = np.sqrt(np.sum(flat**2, axis=1))
    nuis = [derivative(len(flist) + k, p_steps[pn]) * nuisance[pn] for k, pn in enumerate(nuisance)]
    gram, explained = _effective_gram(
        flat, np.stack(nuis).reshape(len(nuis), -1) if nuis else np.zeros((0, flat.shape[1]))
    )
    sigs = []
    for k, f in enumerate(flist):
        fd = plant.fault(f)
        known = float(math.sqrt(lam) / norms[k]) if norms[k] > 0 else math.inf
        mds = float(math.sqrt(lam / gram[k, k])) if gram[k, k] > 0 else math.inf
        if not nuisance:
            mds = known
        rel = None
        if fd.relative_to:
            base = abs(float(healthy.parameters[fd.relative_to]))
            rel = mds / base if base > 0 else None
        tot = norms[k] ** 2
        shares = {
            c: float(np.sum(S[k, ci] ** 2) / tot) if tot > 0 else 0.0
            for ci, c in enumerate(channels)
        }
        sigs.append(
            FaultSignature(
                f, fd.unit, used_steps[f], float(norms[k]), mds, rel, shares, known,
                float(explained[k]),
            )
        )  # fmt: skip
    # pairs
    states = list(plant.state_names)
    state_rows = [res.channels.index(s) for s in states]
    base_states = _bin_means(res.time, res.records, [0], state_rows, opts.t0, bin_seconds, nb)[0]
    spread = {}
    level = {}
    for i, s in enumerate(states):
        m = base_states[i]
        level[s] = float(np.mean(m))
        spread[s] = float(np.std(m) / (abs(np.mean(m)) + 1e-300))
    struct_of = {f: tuple(c) for c in structural_classes for f in c}
    pairs = []
    for i in range(len(flist)):
        for j in range(i + 1, len(flist)):
            a, b = flist[i], flist[j]
            if norms[i] > 0 and norms[j] > 0:
                cos = float(min(1.0, abs(flat[i] @ flat[j]) / (norms[i] * norms[j])))
                sin = math.sqrt(max(0.0, 1.0 - cos * cos))
            else:
                cos, sin = math.nan, 0.0
            cos_p = math.nan
            if gram[i, i] > 0 and gram[j, j] > 0:
                cos_p = float(min(1.0, abs(gram[i, j]) / math.sqrt(gram[i, i] * gram[j, j])))
            size_a = sigs[i].mds_known / sin if sin > 0 else math.inf
            size_b = sigs[j].mds_known / sin if sin > 0 else math.inf
            ok = sin > 1.0 / WEAK_FACTOR and math.isfinite(size_a) and math.isfinite(size_b)
            reason = ""
            if not ok:
                reason = _pair_reason(
                    plant, a, b, norms[i], norms[j], cos, sin, struct_of, spread, level
                )
            pairs.append(PairDistinguishability(a, b, cos, sin, size_a, size_b, ok, reason, cos_p))
    slower = {c: r for c, r in log_rate.items() if c in channels and r < plant.sensor(c).rate}
    if slower:
        said = [
            f"{c} {r:.4g} Hz (the sensor's {plant.sensor(c).rate:.4g})" for c, r in slower.items()
        ]
        notes.append(
            "sample rates of the log: "
            + ", ".join(said)
            + ": fewer samples a bin than the sensor gives, larger sizes"
        )
    late = {f: t for f, t in starts.items() if t > case.options.t0}
    if late:
        notes.append(
            "onsets: "
            + ", ".join(f"{f} from {t:g} s" for f, t in late.items())
            + "; every other fault from the start of the run"
        )
    notes.append(
        f"signatures: second-order finite differences ({len(worlds)} worlds: healthy and two"
        f" per fault and per uncertain parameter, at one and two step magnitudes; shared inputs"
        f" and noise, seed {case.seed}; {1 + len(range(chunk, len(worlds), chunk - 1))}"
        f" engine call(s)), bin means over {bin_seconds:g} s from records at {rate:.4g} Hz"
    )
    if ctl.quantum > 0 and ctl.name in used:
        notes.append(
            f"sensor {ctl.name}: its quantum {ctl.quantum:.3g} {ctl.unit} is counted as noise"
            " (quantum/sqrt(12)) and switched off in the sensitivity run"
        )
    if nuisance:
        absorbed = [s.fault for s in sigs if math.isinf(s.mds) and math.isfinite(s.mds_known)]
        notes.append(
            f"the sizes carry {len(nuisance)} uncertain healthy parameters"
            f" ({', '.join(nuisance)}) within their priors (nominal +- tolerance, uniform; the"
            " estimator's), fitted alongside the fault: a fault that a parameter's spread can"
            " mimic is seen only beyond it; `mds_known` (min_detectable_size_known_parameters)"
            " is the noise floor with every parameter known, e.g. after a healthy reference log"
            + (f"; {', '.join(absorbed)}: absorbed by the priors" if absorbed else "")
        )
    else:
        notes.append(
            "the sizes are the noise floor: the healthy plant known exactly (the scenario's"
            " parameters), no model error"
        )
    notes.append(
        "closed loop: the actuator command moves with the fault and counts as a channel of its"
        " own with independent noise (as in an equation-error fit of bin means), which is not"
        " exactly the information of the measurements given the command"
    )
    return QuantitativeIsolability(
        scenario=case.name,
        duration=duration,
        bin_seconds=float(bin_seconds),
        record_rate=rate,
        false_alarm=float(false_alarm),
        detection=float(detection),
        lam=lam,
        channels=tuple(channels),
        sigma={c: sigma_eff[c] for c in channels},
        faults=tuple(sigs),
        pairs=tuple(pairs),
        notes=tuple(notes),
        priors={pn: float(dict(priors)[pn]) for pn in nuisance},
        onsets=starts,
        rates={c: float(n_per_rows[k][0] / widths[0]) for k, c in enumerate(channels)},
    )


def _effective_gram(faults: np.ndarray, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faults' Fisher information with the nuisance parameters marginalised.

    ``faults`` (n_f x m) are the whitened signatures per unit of each fault, ``nuisance``
    (n_p x m) the whitened signatures per prior sd of each uncertain parameter (so their prior
    precision is the identity): the Schur complement ``F F^T - F N^T (N N^T + I)^-1 N F^T``,
    and per fault the share of ``||F_i||^2`` the parameters explain.  Solved through an SVD of
    ``N`` (the parameters' signatures are often nearly collinear)."""
    g = faults @ faults.T
    if nuisance.shape[0] == 0:
        return g, np.zeros(faults.shape[0])
    u, sv, _ = np.linalg.svd(nuisance.T, full_matrices=False)  # m x p, p
    proj = faults @ u  # n_f x p
    w = sv**2 / (sv**2 + 1.0)
    g_eff = g - (proj * w) @ proj.T
    g_eff = 0.5 * (g_eff + g_eff.T)
    diag = np.diag(g)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(diag > 0, 1.0 - np.diag(g_eff) / diag, 0.0)
    return g_eff, np.clip(share, 0.0, 1.0)


def _pair_reason(
    plant: Plant,
    a: str,
    b: str,
    na: float,
    nb: float,
    cos: float,
    sin: float,
    struct_of: Mapping[str, tuple[str, ...]],
    spread: Mapping[str, float],
    level: Mapping[str, float],
) -> str:
    """Why faults a and b cannot be told apart in this experiment, in words."""
    silent = [f for f, n in ((a, na), (b, nb)) if not n > 0]
    if silent:
        return f"{' and '.join(silent)} leave(s) no trace in the measured channels' bin means"
    if a in struct_of and struct_of.get(a) == struct_of.get(b):
        return (
            f"structurally non-isolable with these sensors (class {'+'.join(struct_of[a])});"
            f" here |cos| = {cos:.4f}"
        )
    common = sorted(_modulating_states(plant, a) & _modulating_states(plant, b))
    steady = [s for s in common if spread[s] < CONSTANT_SPREAD]
    if steady:
        s = steady[0]
        unit = next(x.unit for x in plant.states if x.name == s)
        return (
            f"one {s} only ({s} stays near {level[s]:.4g} {unit}, spread"
            f" {100 * spread[s]:.2g} %): {a} and {b} act alike (|cos| = {cos:.4f}); an"
            f" experiment that varies {s} would separate them"
        )
    return (
        f"their signatures are nearly collinear in this experiment (|cos| = {cos:.4f}): telling"
        f" them apart needs {1 / sin if sin > 0 else math.inf:.3g} times the minimum detectable"
        " size"
    )
