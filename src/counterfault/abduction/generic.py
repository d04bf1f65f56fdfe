"""The generic estimator: any plant the engine can simulate, fitted to a measured log.

An *output-error* fit on the plant's own mechanisms (no reduced model): the plant is driven
**open loop by the log's recorded actuator commands** (each loop's controller output, held
over its control period, replayed as an :class:`~counterfault.control.controller.OpenLoop`
profile), so the feedback loop cannot bias the fit (in closed loop a wrong parameter is
partly hidden by the controller's correction); the known exogenous inputs come from the log
where it carries them, else from the scenario's profiles.  The measured channels the plant
declares (``Plant.estimation.channels``) are compared as **bin means** (``bin_width``,
default 1 s) with the model's noise-free sensor readings:

    r_cb = (mean_b(y_c measured) - mean_b(y_c model)) / (sqrt(sigma_c^2 + q_c^2/12) / sqrt(n_cb))

plus one prior residual per uncertain parameter (the healthy value's uniform prior,
nominal +- tolerance, as a Gaussian of the same sd, in log space), minimised by
``scipy.optimize.least_squares`` (trf, ``x_scale="jac"``).  The Jacobian comes from **one
batched engine call per iteration**: the base world and one world per fitted quantity with
that quantity perturbed (forward differences), all sharing the replayed inputs; a long log is
stepped in segments chained by their final states (open loop and noise-free, the chained run
is the same run) so that memory stays bounded.

What it fits: the parameters with a healthy-value prior (log coordinates), the magnitudes of
the scenario's candidate faults with their windows as given (linear; non-negative faults
bounded at 0), and the initial values of the states ``Plant.estimation.initial`` names.  A
fault and the parameter it shifts (a clog ``az13 - F_C13`` beside the uncertain ``az13``)
trade off exactly along a ridge: the prior on the healthy value decides the split, and the
Laplace covariance ``s^2 (J^T J)^-1`` (``s^2`` the reduced chi-square when above 1) says so:
such a fault is ``determined_by = "prior"`` when the data alone (the prior rows left out of
the information matrix) would leave its sd more than twice the posterior's.

Where the plant names sensors in ``estimation.substitute`` (the motor: its current and
speed), those fast states are read from the log and their equations fitted in integral form,
and only the slow rest is stepped (:mod:`counterfault.abduction.decoupled`): the same fit at
a small part of the cost.  After trf, up to three Gauss-Newton steps (kept only where the cost
falls) finish the walk along ridges that only a prior closes.

What it does not do (docs/abduction.md): multiple shooting.  A channel whose signal
integrates another (the motor's angle) drifts in a free open-loop run; a plant leaves it out
of ``estimation.channels`` and fits the channel it integrates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from counterfault.abduction.problem import (
    INITIAL,
    ONSET,
    AbductionError,
    Estimate,
    FaultEstimate,
    ParameterEstimate,
    Prior,
    Problem,
    one_blas_thread,
    prior_support,
    residual_structure,
    structure_weighted_information,
    truncated_draw,
)
from counterfault.scm.interventions import Fault, World
from counterfault.scm.model import Plant

#: bytes of records one engine call may hold (segments are cut to stay below)
SEGMENT_BYTES = 256e6
#: the model's record rate is at most this [Hz] (a faster channel's bin mean is taken on it)
MAX_RECORD_RATE = 1000.0
#: relative forward-difference step of a fitted coordinate
FD_STEP = 1e-6
#: an onset's finite-difference step, as a share of the bin width (a fault acts from the first
#: step at or after its onset: the bin means move smoothly only over many steps)
ONSET_STEP = 0.05


@dataclass(frozen=True)
class _Drive:
    """What replays the log: open-loop controllers (one per loop) and the exogenous inputs."""

    controllers: tuple[Any, ...]
    exogenous: Any
    notes: tuple[str, ...]


def _commands(problem: Problem) -> _Drive:
    """Each loop's recorded command as an open-loop profile, refused when the log lacks it."""
    from counterfault.control.controller import OpenLoop
    from counterfault.control.profiles import Held
    from counterfault.sim.engine import Exogenous

    plant, log = problem.plant, problem.log
    need = plant.estimation.required_inputs(plant)
    notes: list[str] = []
    ctl_rate = plant.sensor(plant.controlled).rate
    profiles: dict[str, Any] = {}
    missing: list[str] = []
    for name in need:
        if name in log.inputs:
            continue
        meas = [s for s in plant.sensors if s.signal == name and s.name in log.channels]
        if name in plant.actuators and meas:
            # the measured actuator, averaged over each control period (the command is held
            # over it): the command up to the sensor's noise / sqrt(samples per period)
            c = log.channels[meas[0].name]
            k = np.floor((c.t - c.t[0]) * ctl_rate + 1e-6).astype(np.int64)
            n = int(k[-1]) + 1
            cnt = np.bincount(k, minlength=n)
            keep = cnt > 0
            mean = np.bincount(k, c.values, minlength=n)[keep] / cnt[keep]
            profiles[name] = Held(c.t[0] + np.flatnonzero(keep) / ctl_rate, mean)
            notes.append(
                f"the log carries no command {name!r}: the plant is driven by the measured"
                f" {meas[0].name!r} averaged over each control period"
            )
            continue
        missing.append(name)
    if missing:
        raise AbductionError(
            f"{log.source}: the log lacks {missing}, which estimation for {plant.name} needs:"
            " a log must carry each loop's actuator command (the controller's output) and the"
            f" inputs the plant file's [estimation] log_inputs names ({list(need)});"
            f" the log has inputs {list(log.inputs)} and channels {list(log.channels)}"
        )
    for name in plant.actuators:
        if name in log.inputs:
            c = log.inputs[name]
            profiles[name] = Held(c.t, c.values)
            if len(c) > 1 and c.rate < ctl_rate * (1 - 1e-6):
                notes.append(
                    f"the log's command {name!r} is sampled at {c.rate:.6g} Hz, below the"
                    f" controller's {ctl_rate:.6g} Hz: replayed held between its samples"
                )
    ctrls = []
    for a in plant.actuators:
        v = profiles[a].values
        lim = float(np.max(np.abs(v))) * 2.0 + 1.0
        ctrls.append(OpenLoop(command=profiles[a], u_max=lim, u_min=-lim))
    inputs = dict(problem.profiles)
    for name in plant.exogenous_inputs:
        if name in log.inputs:
            c = log.inputs[name]
            inputs[name] = Held(c.t, c.values)
    exo = Exogenous(inputs=inputs)
    return _Drive(tuple(ctrls), exo, tuple(notes))


@dataclass(frozen=True)
class _Bins:
    """The log's bin means of the fitted channels and their standard errors."""

    B: float
    n: int
    t: np.ndarray  # bin starts [s]
    mean: Mapping[str, np.ndarray]
    sig: Mapping[str, np.ndarray]
    use: Mapping[str, np.ndarray]  # bins with samples


def _bin_index(t: np.ndarray, t0: float, B: float) -> np.ndarray:
    # a sample instant k / rate lies a rounding below or above its true value: 1e-9 of a bin
    return np.floor((t - t0) / B + 1e-9).astype(np.int64)


def _measured_bins(problem: Problem, channels: Sequence[str]) -> _Bins:
    from counterfault.abduction.problem import _sensor_table

    B = float(problem.bin_width)
    n = int(math.floor(problem.duration / B + 1e-9))
    if n < 10:
        raise AbductionError(
            f"the log covers {n} bins of {B:g} s: at least 10 are needed for an estimate"
            " (a longer log or a smaller abduction.bin_width)"
        )
    sig, quanta = _sensor_table(problem.plant, problem.sensors)
    mean, se, use = {}, {}, {}
    for c in channels:
        if c not in problem.log.channels:
            raise AbductionError(
                f"{problem.log.source}: the log lacks channel {c!r}, which the fit compares"
                f" (the plant's estimation.channels: {list(channels)})"
            )
        ch = problem.log.channels[c]
        k = _bin_index(ch.t, problem.t0, B)
        ok = (k >= 0) & (k < n)
        cnt = np.bincount(k[ok], minlength=n).astype(float)
        s = np.bincount(k[ok], ch.values[ok], minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s / cnt
        scale = float(np.nanmax(np.abs(m))) if np.any(cnt > 0) else 1.0
        floor = 1e-9 * max(scale, 1e-12)
        noise = math.sqrt(sig[c] ** 2 + quanta[c] ** 2 / 12.0)
        with np.errstate(divide="ignore"):
            se[c] = np.maximum(noise / np.sqrt(np.maximum(cnt, 1.0)), floor)
        use[c] = cnt > 0
        mean[c] = np.where(cnt > 0, m, 0.0)
    t = problem.t0 + B * np.arange(n)
    return _Bins(B, n, t, mean, se, use)


def _record_rate(plant: Plant, channels: Sequence[str], dt: float) -> float:
    """The fastest fitted channel's rate, at most :data:`MAX_RECORD_RATE`, that is a whole
    number of steps of ``dt`` (else the next slower channel's): every channel is sampled at
    least as often as it is measured, up to that cap."""
    rates = sorted({plant.sensor(c).rate for c in channels})
    want = min(max(rates), MAX_RECORD_RATE)
    for r in [want] + rates[::-1]:
        d = 1.0 / (r * dt)
        if abs(d - round(d)) <= 1e-6 * d and round(d) >= 1:
            return r
    return 1.0 / dt


class _Model:
    """Steps batches of candidate worlds over the log (segments chained) and bins them."""

    def __init__(self, problem: Problem, drive: _Drive, bins: _Bins, channels: Sequence[str]):
        from counterfault.sensors.measurement import SensorConfig
        from counterfault.sim.engine import SimOptions

        self.problem, self.drive, self.bins, self.channels = problem, drive, bins, channels
        plant = problem.plant
        self.rate = _record_rate(plant, channels, problem.dt)
        base = problem.sensors if problem.sensors is not None else SensorConfig()
        self.sensors = replace(base, noise=False)
        self.options = SimOptions(
            duration=bins.n * bins.B, dt=problem.dt, record_rate=self.rate, t0=problem.t0
        )
        self.calls = 0
        # the dt check on the first call (the start's worlds); a later trial that leaves the
        # stable range diverges and is caught as a non-finite state
        self.checked = False

    def run(self, worlds: Sequence[World], extra: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Bin means (worlds x bins) of each fitted channel (``<sensor>_meas``, noise-free) and
        of each state in ``extra``."""
        from counterfault.sim.engine import simulate

        plant = self.plant
        cols = [f"{c}_meas" for c in self.channels] + list(extra)
        W, B, n = len(worlds), self.bins.B, self.bins.n
        per_s = W * (len(plant.state_names) + len(plant.actuators) + len(plant.sensors))
        per_s *= self.rate * 8.0
        seg_bins = max(1, int(SEGMENT_BYTES / max(per_s * B, 1.0)))
        sums = {c: np.zeros((W, n)) for c in cols}
        cnts = np.zeros(n)
        ws = list(worlds)
        done = 0
        while done < n:
            m = min(seg_bins, n - done)
            opts = replace(
                self.options,
                t0=self.problem.t0 + done * B,
                duration=m * B,
                check_stability=not self.checked,
            )
            res = simulate(
                plant,
                ws,
                controller=list(self.drive.controllers),
                exogenous=self.drive.exogenous,
                options=opts,
                sensors=self.sensors,
                nominal=self.problem.nominal,
            )
            self.checked = True
            self.calls += 1
            k = _bin_index(res.time, self.problem.t0, B)
            ok = (k >= done) & (k < done + m)
            kk = k[ok] - done
            c_seg = np.bincount(kk, minlength=m).astype(float)
            cnts[done : done + m] += c_seg
            for c in cols:
                idx = res.channels.index(c)
                rec = res.records[:, idx, :][:, ok]
                for w in range(W):
                    sums[c][w, done : done + m] += np.bincount(kk, rec[w], minlength=m)
            ws = [replace(w, initial=res.final(i)) for i, w in enumerate(ws)]
            done += m
        with np.errstate(invalid="ignore", divide="ignore"):
            return {c: sums[c] / cnts for c in cols}

    @property
    def plant(self) -> Plant:
        return self.problem.plant


@dataclass(frozen=True)
class _Coords:
    """The fitted quantities: names, how each maps to a value, where it sits in a world."""

    names: tuple[str, ...]
    kind: tuple[str, ...]  # "log", "linear" (parameters), "fault", "onset", "initial"
    x0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray  # typical size of each coordinate (finite-difference steps)

    def values(self, x: np.ndarray, nominal: Mapping[str, float]) -> dict[str, float]:
        v: dict[str, float] = {}
        for n, k, xi in zip(self.names, self.kind, x, strict=True):
            v[n] = float(nominal[n] * math.exp(xi)) if k == "log" else float(xi)
        return v


def _coords(problem: Problem, priors: Mapping[str, Prior]) -> _Coords:
    plant, nominal = problem.plant, problem.nominal
    names, kind, x0, lo, hi, scale = [], [], [], [], [], []
    # a parameter a candidate fault is a share of (k for FEF4: k_eff = k - FEF4) trades off
    # with it along a ridge only the prior closes: in linear coordinates the ridge is straight,
    # so a Laplace draw along it keeps the effective value the data fix (in log coordinates
    # k0 e^x - FEF4 bends: on the motor's 1200 s log the draws moved k_eff by 1.6 %, and
    # FMF1's overheating verdict read FRAGILE)
    shifted = {plant.fault(f.id).relative_to for f in problem.template.faults}
    for p in plant.parameter_names:
        if p not in priors:
            continue
        names.append(p)
        if nominal[p] > 0 and p not in shifted:
            kind.append("log")
            x0.append(0.0)
            lo.append(-np.inf)
            hi.append(np.inf)
            scale.append(1.0)
        else:
            kind.append("linear")
            x0.append(float(nominal[p]))
            lo.append(-np.inf)
            hi.append(np.inf)
            scale.append(max(abs(float(nominal[p])), 1e-6))
    for f in problem.template.faults:
        fd = plant.fault(f.id)
        typ = abs(f.magnitude)
        if fd.relative_to:
            typ = max(typ, 0.01 * abs(float(nominal[fd.relative_to])))
        typ = max(typ, 1e-9)
        names.append(f.id)
        kind.append("fault")
        if fd.sign == "any":
            x0.append(float(f.magnitude))
            lo.append(-np.inf)
        else:
            # trf needs a start strictly inside the bounds
            x0.append(max(float(f.magnitude), 0.01 * typ))
            lo.append(0.0)
        hi.append(np.inf)
        scale.append(typ)
    t_lo, t_hi = problem.t0, problem.t0 + problem.duration
    for fid in problem.fit_onsets:
        f = next(f for f in problem.template.faults if f.id == fid)
        names.append(ONSET + fid)
        kind.append("onset")
        x0.append(min(max(float(f.start), t_lo + 1e-3 * (t_hi - t_lo)), t_hi))
        lo.append(t_lo)
        hi.append(t_hi)
        scale.append(ONSET_STEP * problem.bin_width / FD_STEP)
    init = _default_initial(problem)
    for s in plant.estimation.initial:
        names.append(INITIAL + s)
        kind.append("initial")
        x0.append(init[s])
        lo.append(-np.inf)
        hi.append(np.inf)
        scale.append(max(abs(init[s]) * 1e-3, 1e-9))
    return _Coords(
        tuple(names),
        tuple(kind),
        np.array(x0, dtype=float),
        np.array(lo, dtype=float),
        np.array(hi, dtype=float),
        np.array(scale, dtype=float),
    )


def _default_initial(problem: Problem) -> dict[str, float]:
    plant = problem.plant
    init = dict(problem.template.initial or {})
    u0 = {n: float(prof(problem.t0)) for n, prof in problem.profiles.items()}
    for a in plant.actuators:
        u0[a] = 0.0
    for s in plant.state_names:
        if s not in init:
            init[s] = float(plant.initial[s](problem.nominal, u0))
    return init


def _world(
    problem: Problem, coords: _Coords, x: np.ndarray, name: str
) -> tuple[World, dict[str, float]]:
    """The candidate world of coordinates ``x`` (parameters clipped to their sign)."""
    plant, tpl = problem.plant, problem.template
    v = coords.values(x, problem.nominal)
    params = dict(tpl.parameters)
    params.update({p: problem.nominal[p] for p in plant.parameter_names if p in problem.nominal})
    for n, k in zip(coords.names, coords.kind, strict=True):
        if k in ("log", "linear"):
            params[n] = v[n]
    for n in list(params):
        try:
            plant.parameter(n).check(params[n])
        except ValueError:
            params[n] = problem.nominal[n]
    faults = []
    for f in tpl.faults:
        m = v.get(f.id, f.magnitude)
        if plant.fault(f.id).sign != "any":
            m = max(m, 0.0)
        start = min(max(v.get(ONSET + f.id, f.start), 0.0), f.end)
        faults.append(Fault(f.id, m, start, f.end))
    initial = dict(tpl.initial) if tpl.initial else None
    fitted_init = {
        n[len(INITIAL) :]: v[n]
        for n, k in zip(coords.names, coords.kind, strict=True)
        if k == "initial"
    }
    if fitted_init:
        initial = {**_default_initial(problem), **(initial or {}), **fitted_init}
    w = World(name, params, tuple(faults), tpl.interventions, group=0, initial=initial)
    return w, v


def _start_from(coords: _Coords, x0: np.ndarray, start: Estimate, problem: Problem) -> np.ndarray:
    """Start values from another estimate (the plant's reduced model: the fast path gives the
    generic fit a start near its optimum; a diagnosis' healthy fit of the same log: the
    onset grid then sees the healthy parameters already fitted).  Its effective values are
    split as this fit's coordinates are: a parameter a fault shifts takes the fault's healthy
    value."""
    x = x0.copy()
    linked = {fe.parameter: fe for fe in start.faults.values() if fe.parameter is not None}
    for j, (n, k) in enumerate(zip(coords.names, coords.kind, strict=True)):
        if k in ("log", "linear"):
            v = linked[n].healthy if n in linked else None
            if v is None and n in start.parameters:
                v = start.parameters[n].estimate
            if k == "log" and v is not None and v > 0 and math.isfinite(v):
                x[j] = math.log(v / problem.nominal[n])
            elif k == "linear" and v is not None and math.isfinite(v):
                x[j] = v
        elif k == "fault" and n in start.faults and start.faults[n].active:
            m = start.faults[n].magnitude
            if math.isfinite(m) and m > coords.lower[j]:
                x[j] = m
    return np.clip(x, coords.lower, coords.upper)


def fit(
    problem: Problem,
    start: Estimate | None = None,
    decouple: bool = True,
    warm: Estimate | None = None,
) -> Estimate:
    """Estimate the factual plant of ``problem`` from its log (see the module docstring);
    ``start``: an estimate whose values start the fit (the plant's reduced model's);
    ``warm``: another fit of the same log (a diagnosis' healthy one) whose parameters start a
    second onset grid;
    ``decouple``: take the plant's substituted states from the log
    (:mod:`counterfault.abduction.decoupled`) where it declares them, else replay them."""
    from scipy.optimize import least_squares

    from counterfault.abduction import decoupled

    t_start = time.perf_counter()
    plant = problem.plant
    est_spec = plant.estimation
    channels = est_spec.fit_channels(plant)
    drive = _commands(problem)
    bins = _measured_bins(problem, channels)
    tol = dict(problem.tolerances)
    priors = {p: Prior(float(problem.nominal[p]), t) for p, t in tol.items() if t > 0.0}
    coords = _coords(problem, priors)
    if not coords.names:
        raise AbductionError(
            f"nothing to estimate for {plant.name}: no candidate fault, no parameter with a"
            " prior (estimation.priors or the plant's uncertain set) and no initial state"
        )
    sub = decoupled.substitution(problem)
    model: Any
    if decouple and sub.pairs:
        decoupled.check_log_rate(problem, sub.pairs)
        model = decoupled.DecoupledModel(problem, drive, bins, channels, sub.pairs, sub.gates)
        bins = model.increments(bins)
        method_notes = [
            f"decoupled: {', '.join(x for _, x in sub.pairs)} taken from the log's"
            f" {', '.join(s for s, _ in sub.pairs)}; their equations fitted in integral form,"
            f" the rest stepped at {model.dt:g} s"
        ]
    else:
        model = _Model(problem, drive, bins, channels)
        method_notes = []
        if decouple and problem.plant.estimation.substitute:
            method_notes.append(f"every state replayed: {sub.reason}")
    increments = {s for s, _ in sub.pairs} if isinstance(model, decoupled.DecoupledModel) else set()
    use = {c: bins.use[c] for c in channels}
    prior_idx = [j for j, n in enumerate(coords.names) if n in priors]
    prior_sd = np.array([priors[coords.names[j]].tolerance / math.sqrt(3.0) for j in prior_idx])
    prior_lin = [coords.kind[j] == "linear" for j in prior_idx]

    def prior_res(x: np.ndarray) -> np.ndarray:
        out = []
        for j, sd, lin in zip(prior_idx, prior_sd, prior_lin, strict=True):
            n = coords.names[j]
            if lin:
                c = priors[n].center
                out.append((x[j] - c) / max(abs(c) * sd, 1e-300))
            else:
                out.append(x[j] / sd)
        return np.array(out, dtype=float)

    def data_res(binned: Mapping[str, np.ndarray], w: int) -> np.ndarray:
        parts = []
        for c in channels:
            r = (bins.mean[c] - binned[f"{c}_meas"][w]) / bins.sig[c]
            if f"{c}_scale" in binned:  # a weight that moves with the parameters (decoupled)
                r = r * binned[f"{c}_scale"][w]
            parts.append(r[use[c]])
        return np.concatenate(parts)

    def clean(r: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(r), np.clip(r, -1e12, 1e12), 1e12)

    onset_j = [j for j, k in enumerate(coords.kind) if k == "onset"]

    def steps(x: np.ndarray) -> np.ndarray:
        h = FD_STEP * np.maximum(np.abs(x), coords.scale)
        h[onset_j] = ONSET_STEP * problem.bin_width  # not relative to the time itself
        return h

    cache: dict[bytes, np.ndarray] = {}

    def simulate_set(xs: Sequence[np.ndarray]) -> list[np.ndarray]:
        worlds = [_world(problem, coords, xi, f"w{j}")[0] for j, xi in enumerate(xs)]
        try:
            binned = model.run(worlds)
        except Exception as exc:  # a trial step that leaves the physical range
            from counterfault.sim.divergence import NonFiniteStateError

            if not isinstance(exc, (NonFiniteStateError, ValueError, FloatingPointError)):
                raise
            return [np.full(sum(int(use[c].sum()) for c in channels), 1e12) for _ in xs]
        return [data_res(binned, j) for j in range(len(xs))]

    def resid(x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in cache:
            cache[key] = simulate_set([x])[0]
        return clean(np.concatenate([cache[key], prior_res(x)]))

    def jac(x: np.ndarray) -> np.ndarray:
        h = steps(x)
        xs = [x]
        for j in range(len(x)):
            xj = x.copy()
            # forward, or backward where the upper bound is near
            if xj[j] + h[j] > coords.upper[j]:
                h[j] = -h[j]
            xj[j] += h[j]
            xs.append(xj)
        rs = simulate_set(xs)
        cache[x.tobytes()] = rs[0]
        base = clean(np.concatenate([rs[0], prior_res(x)]))
        J = np.empty((base.size, len(x)))
        for j in range(len(x)):
            rj = clean(np.concatenate([rs[j + 1], prior_res(xs[j + 1])]))
            J[:, j] = (rj - base) / h[j]
        return J

    x0 = np.clip(coords.x0, coords.lower, coords.upper)
    if start is not None:
        x0 = _start_from(coords, x0, start, problem)
    starts = [x0]
    if onset_j:
        starts = _onset_starts(x0, coords, onset_j, simulate_set, prior_res, problem)
        if warm is not None:
            # the onset grid again with the healthy parameters of a fit of the same log: at the
            # prior centres a fault from the start can stand in for a healthy parameter's
            # offset (a three-tank pump-gain loss from 200 s was put at 26 s), from the fitted
            # ones a fault's effect may be partly absorbed already (a level bias from 250 s
            # went to 589 s): both grids' starts compete by their cost
            xw = _start_from(coords, x0, warm, problem)
            starts += _onset_starts(xw, coords, onset_j, simulate_set, prior_res, problem)
    bounded = bool(np.any(np.isfinite(coords.lower)) or np.any(np.isfinite(coords.upper)))
    box = (coords.lower, coords.upper) if bounded else (-np.inf, np.inf)
    with one_blas_thread():
        # one start, or several (_onset_starts, per onset grid): the one of least starting
        # cost fitted in full, every other for at most OTHER_START_NFEV evaluations (a start
        # far up a ridge would spend hundreds), the lower final cost kept and, where it
        # stopped on that budget, fitted on from there
        c0 = [float(np.sum(resid(xs0) ** 2)) for xs0 in starts] if len(starts) > 1 else [0.0]
        sol = None
        for rank, (xs0, _) in enumerate(sorted(zip(starts, c0, strict=True), key=lambda t: t[1])):
            budget = problem.max_iterations if rank == 0 else OTHER_START_NFEV
            trial = least_squares(
                resid, xs0, jac=jac, method="trf", x_scale="jac", bounds=box, max_nfev=budget
            )
            good = bool(np.all(np.isfinite(trial.x))) and (trial.status > 0 or rank > 0)
            if sol is None or (good and trial.cost < sol.cost):
                sol = trial
        if sol is not None and sol.status == 0 and len(starts) > 1:
            sol = least_squares(
                resid,
                sol.x,
                jac=jac,
                method="trf",
                x_scale="jac",
                bounds=box,
                max_nfev=problem.max_iterations,
            )
    assert sol is not None
    if sol.status <= 0 or not np.all(np.isfinite(sol.x)):
        raise AbductionError(
            f"the fit of {plant.name} to {problem.log.source} did not converge"
            f" ({sol.message.rstrip('.')}; cost {sol.cost:.4g} after {sol.nfev} evaluations):"
            " no estimate, no verdict"
        )
    x, Jm = _polish(sol.x, resid, jac, coords)
    r_data = cache[x.tobytes()]
    n_data = r_data.size
    chi2 = float(np.sum(r_data**2))
    s2 = max(1.0, chi2 / max(n_data - len(x), 1))
    H = Jm.T @ Jm
    # each channel's rows weighted by its residuals' structure, as in the reduced model
    # (problem.structure_weighted_information): the MAP residuals, channel by channel
    sizes = np.cumsum([0] + [int(use[c].sum()) for c in channels])
    parts = {c: r_data[sizes[k] : sizes[k + 1]] for k, c in enumerate(channels)}
    shape = {c: residual_structure(parts[c]) for c in channels}
    Hw = structure_weighted_information(Jm, parts, channels, shape)
    # inverted in coordinates scaled to unit curvature: the quantities differ by many orders
    # of magnitude (a leak area in m^2 beside log-parameters), and a pseudo-inverse of the
    # raw matrix would cut a direction only the priors close (its variance set to 0, not
    # large)
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    dw = np.sqrt(np.maximum(np.diag(Hw), 1e-300))
    cov = np.linalg.pinv(Hw / np.outer(dw, dw)) / np.outer(dw, dw) * s2
    cov = 0.5 * (cov + cov.T)
    # a fault acts from the first step at or after its onset: the model sees the onset only
    # to within its step (the decoupled model's 50 ms), a uniform error of that width
    step = float(getattr(model, "dt", problem.dt))
    for j in onset_j:
        cov[j, j] += step**2 / 12.0
    sd_x = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # what the data alone determine: the information of the data residuals only (the prior
    # rows left out), regularised so that a ridge the priors close shows as a huge sd
    Jd = Jm[:n_data]
    Hd = (Jd.T @ Jd) / np.outer(d, d) + 1e-12 * np.eye(len(x))
    try:
        sd_data = np.sqrt(np.clip(np.diag(np.linalg.inv(Hd)) / d**2 * s2, 0.0, None))
    except np.linalg.LinAlgError:
        sd_data = np.full(len(x), np.inf)
    v = coords.values(x, problem.nominal)

    # per-channel fit, the model's bin means, hidden states and their band
    report = tuple(s for s in est_spec.report if s in plant.state_names)
    rng = np.random.default_rng(problem.seed)
    # the posterior draws within the faults' signs and the priors' supports (Estimate.draw)
    kinds = dict(zip(coords.names, coords.kind, strict=True))
    sup_lo, sup_hi = prior_support(coords.names, kinds, priors)
    lower = np.maximum(coords.lower, sup_lo)
    draws = [truncated_draw(rng, x, cov, lower, upper=sup_hi) for _ in range(problem.band_samples)]
    draws = [np.clip(d, coords.lower, coords.upper) for d in draws]
    # a draw from a poorly determined direction (a ridge only a broad prior closes) must not
    # overflow: log-coordinates are held within a factor e^6 of nominal, as the reduced fit's
    logc = np.array([k == "log" for k in coords.kind], dtype=bool)
    draws = [np.where(logc, np.clip(d, -6.0, 6.0), d) for d in draws]
    worlds = [_world(problem, coords, xi, f"b{j}")[0] for j, xi in enumerate([x] + draws)]
    try:
        binned = model.run(worlds, extra=report)
    except Exception:  # a draw that diverges: the MAP alone, the band left open
        binned = model.run(worlds[:1], extra=report)
    fit_rms: dict[str, float] = {}
    structure = shape  # the MAP world's residuals, as the covariance weighted them
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for c in channels:
        model_c = binned[f"{c}_meas"][0]
        r = (bins.mean[c] - model_c) / bins.sig[c]
        if f"{c}_scale" in binned:
            r = r * binned[f"{c}_scale"][0]
        r = r[use[c]]
        fit_rms[c] = float(np.sqrt(np.mean(r**2))) if r.size else math.nan
        key = f"{c} (increment per bin)" if c in increments else c
        series[key] = (np.where(use[c], bins.mean[c], np.nan), model_c)
    hidden = {}
    with np.errstate(invalid="ignore"):
        for s in report:
            arr = binned[s]
            lo_, hi_ = (
                (np.percentile(arr[1:], 2.5, axis=0), np.percentile(arr[1:], 97.5, axis=0))
                if arr.shape[0] > 1
                else (np.full(bins.n, np.nan), np.full(bins.n, np.nan))
            )
            hidden[s] = np.vstack([lo_, arr[0], hi_])

    parameters: dict[str, ParameterEstimate] = {}
    faults: dict[str, FaultEstimate] = {}
    for j, (n, k) in enumerate(zip(coords.names, coords.kind, strict=True)):
        if k in ("log", "linear"):
            sd = v[n] * sd_x[j] if k == "log" else sd_x[j]
            pr = priors.get(n)
            by = "data" if pr is None or sd < 0.5 * pr.sd else "prior"
            parameters[n] = ParameterEstimate(v[n], float(sd), by, pr)
        elif k == "initial":
            parameters[n] = ParameterEstimate(v[n], float(sd_x[j]), "data", None)
    for j, (n, k) in enumerate(zip(coords.names, coords.kind, strict=True)):
        if k != "fault":
            continue
        fd = plant.fault(n)
        mag = v[n] if fd.sign == "any" else max(v[n], 0.0)
        sd = float(sd_x[j])
        # the priors decide when they at least halve the sd the data alone would leave
        by = "prior" if float(sd_data[j]) > 2.0 * sd else "data"
        active = not (by == "data" and abs(mag) < 2.0 * sd)
        if fd.sign != "any" and mag <= 0.0:
            active = False
        on = ONSET + n
        onset = onset_sd = None
        if on in coords.names:
            jo = coords.names.index(on)
            onset, onset_sd = float(x[jo]), float(sd_x[jo])
        faults[n] = FaultEstimate(n, mag, 0.0, mag, sd, by, active, None, onset, onset_sd)
    notes = method_notes + list(drive.notes) + _collinear_notes(coords, cov)
    return Estimate(
        plant=plant,
        names=coords.names,
        x=x,
        cov=cov,
        nominal=dict(problem.nominal),
        priors=priors,
        parameters=parameters,
        faults=faults,
        fit=fit_rms,
        adequacy_limit=problem.adequacy_limit,
        structure=structure,
        structure_limit=problem.structure_limit,
        hidden_t=bins.t,
        hidden=hidden,
        template=problem.template,
        series=series,
        notes=tuple(notes),
        seconds=time.perf_counter() - t_start,
        nfev=int(sol.nfev),
        bin_width=bins.B,
        method="generic",
        coords=dict(zip(coords.names, coords.kind, strict=True)),
        engine_calls=model.calls,
        chi2=chi2,
        prior_chi2=float(np.sum(prior_res(x) ** 2)),
        n_data=int(n_data),
        information=H,
    )


def _polish(x, resid, jac, coords: _Coords, steps: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton steps from the solver's answer, each kept only if it lowers the cost;
    returns the point and its Jacobian.

    trf's trust region is scaled by the Jacobian's columns (``x_scale="jac"``): along a ridge
    that only a prior closes (a healthy value and the fault that shifts it, k and FEF4) the
    scaled steps are tiny, and trf stops where the ridge was reached, not at the prior's
    centre (on the motor with an onset to find: k at 5 prior sd, prior chi-square 25).  The
    problem is nearly linear there, so one full step lands on the MAP."""
    J = jac(x)
    r = resid(x)
    for _ in range(steps):
        d = np.sqrt(np.maximum(np.sum(J**2, axis=0), 1e-300))
        dx = -np.linalg.lstsq(J / d, r, rcond=None)[0] / d
        xn = np.clip(x + dx, coords.lower, coords.upper)
        rn = resid(xn)
        if not float(rn @ rn) < float(r @ r) * (1.0 - 1e-12):
            break
        x, r = xn, rn
        J = jac(x)
    return x, J


#: onsets tried per estimated onset before the local fit (the cost is far from quadratic in an
#: onset: a start far from the truth would take the local fit hundreds of steps)
ONSET_GRID = 24
#: the profiled onset grid gives a second start where its cost is below this share of the
#: held grid's, or below it and below the cost without the fault by PROFILE_DROP (a
#: chi-square drop of 3 sigma for one quantity; near its detectable size a fault lowers the
#: cost by a fifth, not a half, and the held grid, the guess 11 times too large, put a
#: three-tank clog at 3.9x its MDS at the log's end, 597.7 s for 268 s); every start but
#: the best is fitted for at most OTHER_START_NFEV evaluations
PROFILE_GAIN = 0.5
PROFILE_DROP = 9.0
OTHER_START_NFEV = 25


def _onset_starts(x0, coords, onset_j, simulate_set, prior_res, problem) -> list[np.ndarray]:
    """Start values of the estimated onsets: each, in turn, the best of a grid over the log
    (one batched engine call per onset, with one world more without the fault), the others
    held; one start, or two where profiling the magnitude finds a far better onset.

    The first start holds each fault's magnitude at its guess.  A guess far from the truth
    misleads that grid (the least bad onset is the end of the log, where the fault acts
    nowhere, and the local fit never left it: a three-tank leak guessed 30 times too large
    did not converge in 900 evaluations), so the magnitude is also profiled out at every
    grid point: the residual is linear in a small fault, so the world without it and each
    grid world with the guess ``m0`` give the slope ``s = (r(m0) - r(0)) / m0`` and the best
    magnitude ``m* = -s.r(0) / s.s`` (at least 0 for a fault of one sign).  Where that cost
    is below :data:`PROFILE_GAIN` times the held one, or below the held one and the cost
    without the fault by :data:`PROFILE_DROP`, a second start takes the profiled
    onset and the best of ``m*`` and a ladder of magnitudes below the guess; the caller fits
    from each start (the others than the least costly on a budget) and keeps the lower final
    cost (several faults profiled one at a time each take the others' effect, which can make
    the second the worse)."""
    t_lo, t_hi = problem.t0, problem.t0 + problem.duration
    grid = t_lo + (t_hi - t_lo) * (np.arange(ONSET_GRID) + 0.5) / ONSET_GRID
    mag_of = {
        j: coords.names.index(coords.names[j][len(ONSET) :])
        for j in onset_j
        if coords.names[j][len(ONSET) :] in coords.names
    }
    seen: dict[bytes, np.ndarray] = {}

    def run(xs: list[np.ndarray]) -> list[np.ndarray]:
        # the second pass starts where the first did: its held grid is not simulated again
        todo = [xi for xi in xs if xi.tobytes() not in seen]
        for xi, r in zip(todo, simulate_set(todo) if todo else [], strict=True):
            seen[xi.tobytes()] = r
        return [seen[xi.tobytes()] for xi in xs]

    starts = []
    for profile in (False, True):
        x = x0.copy()
        changed = False
        for j in onset_j:
            m = mag_of.get(j)
            xs = []
            for g in grid:
                xg = x.copy()
                xg[j] = g
                xs.append(xg)
            use_off = profile and m is not None and x[m] != 0.0
            off = x.copy()
            if use_off:
                off[m] = 0.0
            rs = run([off, *xs] if use_off else xs)
            grid_rs = rs[1:] if use_off else rs
            held = [
                float(np.sum(r**2) + np.sum(prior_res(xg) ** 2))
                for r, xg in zip(grid_rs, xs, strict=True)
            ]
            k = int(np.argmin(held))
            x[j] = grid[k]
            if not use_off:
                continue
            r0, prior = rs[0], float(np.sum(prior_res(off) ** 2))
            m0 = float(xs[0][m])
            c_off = float(np.sum(r0**2)) + prior  # the cost without the fault
            best = (c_off, float(grid[-1]), 0.0)
            for g, rg in zip(grid, grid_rs, strict=True):
                slope = (rg - r0) / m0
                ss = float(slope @ slope)
                if not (ss > 0 and np.all(np.isfinite(slope))):
                    continue
                mstar = -float(slope @ r0) / ss
                if coords.lower[m] >= 0.0:
                    mstar = max(mstar, 0.0)
                cost = float(np.sum((r0 + mstar * slope) ** 2)) + prior
                if cost < best[0]:
                    best = (cost, float(g), mstar)
            if best[0] < held[k] and (
                best[0] < PROFILE_GAIN * held[k] or c_off - best[0] > PROFILE_DROP
            ):
                changed = True
                x[j] = best[1]
                # the linearised m* errs where the guess is far into the nonlinear range (a
                # tank drained by a leak 30 times too large): the magnitude is the best of
                # m* and a geometric ladder below the guess, by the actual cost
                mags = [best[2]] + list(m0 * np.logspace(-4.0, 0.0, 9))
                if coords.lower[m] >= 0.0:  # trf needs a start strictly inside the bounds
                    mags = [max(v, 1e-4 * abs(m0)) for v in mags]
                trials = []
                for v in mags:
                    xt = x.copy()
                    xt[m] = v
                    trials.append(xt)
                costs = [
                    float(np.sum(r**2) + np.sum(prior_res(xt) ** 2))
                    for r, xt in zip(run(trials), trials, strict=True)
                ]
                x[m] = mags[int(np.argmin(costs))]
        if not profile or changed:
            starts.append(x)
    return starts


def _collinear_notes(coords: _Coords, cov: np.ndarray) -> list[str]:
    """A pair of faults the log cannot tell apart: their posterior correlation near -1 (one
    grows as the other shrinks: only their combined effect is seen)."""
    out = []
    fj = [j for j, k in enumerate(coords.kind) if k == "fault"]
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    for a in range(len(fj)):
        for b in range(a + 1, len(fj)):
            i, j = fj[a], fj[b]
            rho = cov[i, j] / (sd[i] * sd[j])
            if abs(rho) > 0.95:
                out.append(
                    f"{coords.names[i]} and {coords.names[j]} act alike on this log (posterior"
                    f" correlation {rho:+.2f}): only their combined effect is determined, their"
                    " split rests on the priors"
                )
    return out
