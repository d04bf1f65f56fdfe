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

How the signatures are measured (one engine call): the experiment's healthy world and one
world per fault with a small magnitude (``step``), all sharing the scenario's inputs,
controller and noise stream, are stepped together; the difference of each sensor's signal (the
true value the sensor reads, so the encoder's quantum does not turn a 1e-6 rad difference into
a random 6e-3 rad one) divided by the step is the sensitivity.  The controlled sensor's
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
from dataclasses import dataclass, replace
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
    detectable size [fault unit] (inf when it leaves no trace), ``mds_relative`` the same as a
    fraction of the parameter it is relative to (None if none), ``channels`` the share of
    ||S_i||^2 each channel carries, ``step`` the finite-difference magnitude used."""

    fault: str
    unit: str
    step: float
    norm: float
    mds: float
    mds_relative: float | None
    channels: Mapping[str, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", MappingProxyType(dict(self.channels)))
        if not self.step > 0 or not self.norm >= 0:
            raise ValueError(f"fault {self.fault}: step must be > 0 and norm >= 0")

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "step": self.step,
            "signature_norm": self.norm,
            "min_detectable_size": self.mds,
            "min_detectable_relative": self.mds_relative,
            "channel_shares": dict(self.channels),
        }


@dataclass(frozen=True)
class PairDistinguishability:
    """Faults ``a`` and ``b``: ``cos`` of the angle between their signatures (|cos|, since the
    other fault's size is free in sign), ``relative`` = min_b ||S_a x - S_b y|| / ||S_a x|| =
    sin of the angle, ``size_a`` / ``size_b`` the size [fault unit] from which each is told
    from the other, ``distinguishable`` (within :data:`WEAK_FACTOR` of the minimum detectable
    size), ``reason`` in words when not."""

    a: str
    b: str
    cos: float
    relative: float
    size_a: float
    size_b: float
    distinguishable: bool
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "faults": [self.a, self.b],
            "cos_angle": self.cos,
            "distinguishability": self.relative,
            "isolation_size": {self.a: self.size_a, self.b: self.size_b},
            "distinguishable": self.distinguishable,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class QuantitativeIsolability:
    """The quantitative part of an isolability analysis for one experiment.

    ``duration`` [s], ``bin_seconds`` [s], ``record_rate`` [Hz] of the sensitivity run;
    ``false_alarm`` and ``detection`` the design probabilities and ``lam`` their lambda;
    ``sigma`` the effective noise per channel [sensor unit]; ``faults`` one signature each;
    ``pairs`` every pair once; ``notes`` what the numbers rest on.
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", MappingProxyType(dict(self.sigma)))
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
    progress: Any = None,
) -> QuantitativeIsolability:
    """The quantitative isolability of ``case``'s experiment (its reference, load, ambient,
    controller, sensors and duration), measured at the healthy plant with the case's
    parameters.  ``sensors`` default to all of the plant's; ``faults`` to all of its faults;
    ``steps`` override the finite-difference magnitudes [fault unit]; ``structural_classes``
    (from the structural part) give the reason for pairs that structure already merges."""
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
        worlds.append(replace(healthy, name=f"step:{f}", faults=(Fault(f, h),)))
    # records: at most the fastest used sensor's rate, within the memory budget
    n_channels = len(plant.state_names) + len(plant.actuators) + len(plant.sensors)
    fastest = max(plant.sensor(s).rate for s in used)
    afford = memory_budget / (len(worlds) * n_channels * 8.0 * duration)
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
    res = simulate_comparison(
        replace(case, sensors=sens_cfg), worlds, options=opts, progress=progress
    )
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
        n_per_rows.append(plant.sensor(sname).rate * widths)
        sigma_rows.append(sigma_eff[sname])
    control_rate = plant.sensor(plant.controlled).rate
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
    means = _bin_means(res.time, res.records, range(len(worlds)), rows, opts.t0, bin_seconds, nb)
    if np.isnan(means).any():
        raise QuantitativeError("a bin holds no recorded sample; use longer bins")
    n_per = np.array(n_per_rows)
    weight = np.sqrt(n_per) / np.array(sigma_rows)[:, None]
    S = np.stack(
        [((means[k + 1] - means[0]) / used_steps[f]) * weight for k, f in enumerate(flist)]
    )  # faults x channels x bins
    flat = S.reshape(len(flist), -1)
    norms = np.sqrt(np.sum(flat**2, axis=1))
    sigs = []
    for k, f in enumerate(flist):
        fd = plant.fault(f)
        mds = math.sqrt(lam) / norms[k] if norms[k] > 0 else math.inf
        rel = None
        if fd.relative_to:
            base = abs(float(healthy.parameters[fd.relative_to]))
            rel = mds / base if base > 0 else None
        tot = norms[k] ** 2
        shares = {
            c: float(np.sum(S[k, ci] ** 2) / tot) if tot > 0 else 0.0
            for ci, c in enumerate(channels)
        }
        sigs.append(FaultSignature(f, fd.unit, used_steps[f], float(norms[k]), mds, rel, shares))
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
            size_a = sigs[i].mds / sin if sin > 0 else math.inf
            size_b = sigs[j].mds / sin if sin > 0 else math.inf
            ok = sin > 1.0 / WEAK_FACTOR and math.isfinite(size_a) and math.isfinite(size_b)
            reason = ""
            if not ok:
                reason = _pair_reason(
                    plant, a, b, norms[i], norms[j], cos, sin, struct_of, spread, level
                )
            pairs.append(PairDistinguishability(a, b, cos, sin, size_a, size_b, ok, reason))
    notes.append(
        f"signatures: finite differences of one engine run ({len(worlds)} worlds: healthy and one"
        f" per fault at the step magnitudes, shared inputs and noise, seed {case.seed}), bin means"
        f" over {bin_seconds:g} s from records at {rate:.4g} Hz"
    )
    if ctl.quantum > 0 and ctl.name in used:
        notes.append(
            f"sensor {ctl.name}: its quantum {ctl.quantum:.3g} {ctl.unit} is counted as noise"
            " (quantum/sqrt(12)) and switched off in the sensitivity run"
        )
    notes.append(
        "the sizes are the noise floor: the healthy plant known exactly (the scenario's"
        " parameters), no model error; a fault that moves a parameter with a prior spread is"
        " only told from that spread well above these sizes"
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
    )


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
