"""The generic estimator's decoupled model: measured fast states taken from the log.

A plant declares, in ``estimation.substitute``, sensors that read states directly and whose
states are fast against a bin (they settle within a small part of it) and measured with
little noise: the motor's current and speed.  Simulating those states from the replayed
commands takes the plant's smallest step (the electrical pole, the friction law near zero
speed) over the whole log, for every world of every Jacobian.  Here they are not simulated:

* each substituted state ``s`` becomes an **input** read from the log (its samples, averaged
  over each step of the fit), so every mechanism that reads ``s`` sees the measured value;
* its own equation ``ds/dt = f_s`` is fitted in **integral form** (an equation error): a
  quadrature state ``int_s`` with ``d int_s/dt = f_s`` accumulates the model's increment over
  each bin, compared with the measured increment ``s(t_b + B) - s(t_b)``;
* every other state is simulated as before (for the motor the winding and housing
  temperatures and the angle), and each fitted output channel and reported state is
  averaged over each bin by a quadrature ``mean_x`` with ``d mean_x/dt = x`` (its increment
  over a bin divided by ``B`` is the bin mean), so the engine records only at bin edges.

The derived plant is slow, so RK4 takes steps of ``B / STEPS_PER_BIN`` (50 ms at 1 s bins;
at most ``MAX_STEP``), checked against the plant's own dt check and halved until it passes.
The cost is that of the remaining slow states at that step: for the motor's 1200 s log,
2.4e4 steps a world instead of 1.2e7.

The residual of a substituted channel has two sources of noise, both from the sensors: the
two edge samples (``2 (sigma^2 + q^2/12)``) and the noise of the measured inputs integrated
through ``f_s`` (``sum_m (df_s/dx_m)^2 (sigma_m^2 + q_m^2/12) B / r_m`` for substituted
inputs ``m`` sampled at ``r_m`` in the log); the derivatives are taken at the log's bin
means by the plant's reference right-hand side, and rescaled per world by its own parameters
at one reference bin (the integrated noise of the current scales by 1/L: with a fixed weight
the fit shrank its residuals by inflating L).  What the decoupled model assumes
(docs/abduction.md): the substituted sensors have no fault of their own and read their
states without gain error; a nonlinear term of a substituted state is evaluated on its
measured (noisy, step-averaged) value, so its bias is of order sigma^2 over the signal's
square (for the motor's current, 4e-4 A^2 against 36 A^2).

A **gate** (a switching function of the state, the plant's ``gates``: the motor's commutator
sectors ``gate(theta, theta0, delta)``) switches far faster than the fit's step.  Where every
state a gate reads is measured in the log (the motor's encoder angle), the gate too becomes an
input: the share of each interval between the log's samples that it is open, the angle linear
between them (exact for a sector gate; any other gate evaluated on sub-samples, at most a
quarter of its narrowest width apart, :func:`gate_means`), averaged over each step, so a
candidate fault with a gate shape (FEF3, FMF4) acts through the fraction of each step its gate
is open.  The mechanisms a gate enters are linear in it for the motor (``FEF3 * g_c``,
``FMF4 * g_p``), so the step mean is exact up to the angle's sampling; a gate whose states
are not in the log leaves a shaped candidate to the full replay.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from counterfault.abduction.problem import AbductionError, Problem
from counterfault.scm.interventions import World
from counterfault.scm.model import Input, Plant, Sensor, State

#: steps of the fit per bin (the largest step; halved while the dt check refuses it), and
#: the longest step [s] whatever the bin (the inputs are averaged over a step)
STEPS_PER_BIN = 20
MAX_STEP = 0.05
#: prefix of a substituted state's quadrature (its model increment over a bin)
INT = "int_"
#: prefix of a channel's or reported state's running integral (its bin mean times B)
MEAN = "mean_"


@dataclass(frozen=True)
class Substitution:
    """Which sensors stand in for which states, and why a plant is not decoupled."""

    pairs: tuple[tuple[str, str], ...]  # (sensor, state)
    reason: str | None  # None: decoupled; else why the full replay serves
    #: gate algebraics taken from the log: gate -> {state it reads: the sensor that reads it}
    gates: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = ()


def substitution(problem: Problem) -> Substitution:
    """The plant's declared substitutions, or the reason they cannot serve this problem."""
    plant = problem.plant
    declared = plant.estimation.substitute
    if not declared:
        return Substitution((), "the plant declares no substituted sensors")
    # (a substituted sensor is a fitted channel: a log without it is refused before this)
    pairs = tuple((s, plant.sensor(s).signal) for s in declared)
    gates, blind = log_gates(problem)
    shaped = [f.id for f in problem.template.faults if plant.fault(f.id).shape]
    if shaped and blind:
        return Substitution(
            (),
            f"candidate faults {shaped} act through a gate faster than the fit's step, and the"
            f" log does not measure what gate(s) {blind} read",
        )
    states = {x for _, x in pairs}
    touched = [
        iv for iv in problem.template.interventions if getattr(iv, "variable", None) in states
    ]
    if touched:
        return Substitution((), "the scenario intervenes on a substituted state")
    # the gates become inputs only where a candidate acts through one (each costs an
    # evaluation over the log's samples per fit, and the derived plant is another kernel)
    return Substitution(pairs, None, gates if shaped else ())


def log_gates(problem: Problem) -> tuple[tuple, list[str]]:
    """The plant's gates the log can evaluate (every state each reads has a sensor in the
    log, every other name is a parameter), as (gate, ((state, sensor), ...)) pairs, and the
    gates it cannot."""
    plant = problem.plant
    alg = {a.name: a for a in plant.algebraics}
    states = set(plant.state_names)
    params = set(plant.parameter_names)
    ok, blind = [], []
    for g in plant.gates:
        reads = alg[g].expr.names
        via = []
        for nm in reads:
            if nm in params:
                continue
            sensor = next(
                (
                    sn.name
                    for sn in plant.sensors
                    if sn.signal == nm and nm in states and sn.name in problem.log.channels
                ),
                None,
            )
            if sensor is None:
                via = None
                break
            via.append((nm, sensor))
        if via is None:
            blind.append(g)
        else:
            ok.append((g, tuple(via)))
    return tuple(ok), blind


#: a gate's sub-samples: the angle moves at most this fraction of the gate's narrowest
#: width between two (linear interpolation of the log's samples), at most MAX_UPSAMPLE
GATE_RESOLUTION = 0.25
MAX_UPSAMPLE = 16


def _vector_functions() -> dict[str, Any]:
    two_pi = 2.0 * math.pi

    def wrap(x: np.ndarray) -> np.ndarray:
        return x - two_pi * np.floor((x + math.pi) / two_pi)

    return {
        "exp": np.exp,
        "tanh": np.tanh,
        "abs": np.abs,
        "sign": np.sign,
        "sqrt": np.sqrt,
        "wrap_pi": wrap,
        "gate": lambda th, th0, d: (np.abs(wrap(th - th0)) <= d).astype(float),
        "min": np.minimum,
        "max": np.maximum,
    }


def gate_means(
    problem: Problem, gate: str, via: Sequence[tuple[str, str]], t0: float, dt: float, n: int
) -> np.ndarray:
    """The mean of ``gate`` over each of ``n`` steps of ``dt`` from ``t0``, evaluated on the
    log's samples of the states it reads (linearly interpolated so that a state moves at most
    :data:`GATE_RESOLUTION` of the gate's narrowest parameter between sub-samples), with the
    problem's nominal parameters."""
    plant = problem.plant
    expr = next(a.expr for a in plant.algebraics if a.name == gate)
    params = {k: float(v) for k, v in problem.nominal.items() if k in expr.names}
    chans = {x: problem.log.channels[s] for x, s in via}
    exact = _sector_open_share(expr, params, chans)
    if exact is not None:
        c = next(iter(chans.values()))
        return step_means(c.t, exact, t0, dt, n)
    t = next(iter(chans.values())).t
    widths = [abs(v) for v in params.values() if v != 0.0]
    up = 1
    if widths and len(t) > 1:
        step = max(float(np.max(np.abs(np.diff(c.values)))) for c in chans.values())
        up = int(min(MAX_UPSAMPLE, max(1, math.ceil(step / (GATE_RESOLUTION * min(widths))))))
    if up > 1:
        tt = np.linspace(t[0], t[-1], (len(t) - 1) * up + 1)
    else:
        tt = t
    values: dict[str, Any] = dict(params)
    for x, c in chans.items():
        values[x] = np.interp(tt, c.t, c.values) if up > 1 else c.values
    g = np.broadcast_to(np.asarray(expr.evaluate(values, _vector_functions()), float), tt.shape)
    return step_means(tt, g, t0, dt, n)


def _sector_open_share(expr: Any, params: Mapping[str, float], chans: Mapping[str, Any]):
    """For a gate that is one call ``gate(theta, theta0, delta)`` (theta a logged state, the
    others parameters or numbers): per interval between the log's samples, the share of the
    time it is open with theta linear between the samples (exact for that interpolation; an
    evenly sampled rotation commensurate with the sector would alias a sampled gate by a
    whole sample per pass), as a value held from each sample; None for any other gate."""
    import ast

    if not expr.is_call("gate"):
        return None
    args = ast.parse(expr.source, mode="eval").body.args
    if not (isinstance(args[0], ast.Name) and args[0].id in chans):
        return None
    vals = []
    for a in args[1:]:
        if isinstance(a, ast.Name) and a.id in params:
            vals.append(params[a.id])
        elif isinstance(a, ast.Constant) and isinstance(a.value, (int, float)):
            vals.append(float(a.value))
        else:
            return None
    th0, delta = vals
    x = np.asarray(chans[args[0].id].values, dtype=float)
    two_pi = 2.0 * math.pi
    width = min(max(2.0 * delta, 0.0), two_pi)

    def cumulative(v: np.ndarray) -> np.ndarray:
        # the open measure of (-inf, v] counted from a period's start, the sector centred
        # at pi within each period [0, 2 pi) of y = v - theta0 + pi
        y = v - th0 + math.pi
        k = np.floor(y / two_pi)
        r = y - two_pi * k
        return k * width + np.clip(r - (math.pi - 0.5 * width), 0.0, width)

    c = cumulative(x)
    dx = np.diff(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(np.abs(dx) > 1e-12, np.diff(c) / dx, 0.0)
    still = np.abs(dx) <= 1e-12
    if still.any():  # no motion over the interval: the gate's value at its start
        share[still] = np.abs(_vector_functions()["wrap_pi"](x[:-1][still] - th0)) <= delta
    return np.append(share, share[-1] if share.size else 0.0)


def derived_plant(
    plant: Plant,
    pairs: Sequence[tuple[str, str]],
    means: Sequence[str],
    dt: float,
    gates: Sequence[str] = (),
) -> Plant:
    """The plant with each substituted state an input and its equation a quadrature, plus a
    running integral of each signal in ``means``, each gate in ``gates`` an input; every
    sensor sampled at each step."""
    from counterfault.scm.expr import Expression

    subs = {x: s for s, x in pairs}
    gate_inputs = [
        Input(a.name, a.unit, f"{a.doc} (its mean over a step, from the log)")
        for a in plant.algebraics
        if a.name in gates
    ]
    states: list[State] = [st for st in plant.states if st.name not in subs]
    for st in plant.states:
        if st.name in subs:
            states.append(
                State(INT + st.name, f"{st.unit}", f"integral of d{st.name}/dt", st.derivative)
            )
    units = {**{s.name: s.unit for s in plant.states}, **{a.name: a.unit for a in plant.algebraics}}
    units.update({u.name: u.unit for u in plant.inputs})
    for m in means:
        states.append(State(MEAN + m, f"{units.get(m, '1')}*s", f"integral of {m}", Expression(m)))
    inputs = (
        list(plant.inputs)
        + [
            Input(st.name, st.unit, f"{st.doc} (from the log)")
            for st in plant.states
            if st.name in subs
        ]
        + gate_inputs
    )
    faults = tuple(
        replace(f, mechanism=INT + f.mechanism) if f.mechanism in subs else f for f in plant.faults
    )
    sensors = tuple(
        Sensor(s.name, s.signal, 1.0 / dt, s.sigma, s.unit, s.quantum) for s in plant.sensors
    )
    initial = {k: v for k, v in plant.initial.items() if k not in subs}
    for st in states:
        if st.name not in initial:
            initial[st.name] = _zero
    kept = tuple(st.name for st in states)
    orig_probes = plant.stiff_probes

    def probes(p: Mapping[str, float], u: Mapping[str, float]) -> list[dict[str, float]]:
        out = []
        for pr in orig_probes(p, u):
            out.append({k: float(pr.get(k, 0.0)) for k in kept})
        return out

    return Plant(
        name=f"{plant.name}_decoupled",
        doc=f"{plant.name} with {sorted(subs)} taken from the log (estimation)",
        parameters=plant.parameters,
        inputs=tuple(inputs),
        states=tuple(states),
        algebraics=tuple(a for a in plant.algebraics if a.name not in gates),
        faults=faults,
        sensors=sensors,
        loops=plant.loops,
        initial=initial,
        stiff_probes=probes,
        roles=plant.roles,
        uncertain=plant.uncertain,
        gates=tuple(g for g in plant.gates if g not in gates),
    )


def _zero(p: Mapping[str, float], u: Mapping[str, float]) -> float:
    return 0.0


def step_means(
    times: np.ndarray, values: np.ndarray, t0: float, dt: float, n: int, linear: bool = False
) -> np.ndarray:
    """Means over the steps ``[t0 + j dt, t0 + (j+1) dt)`` of a signal held from each sample
    to the next (a command), or with ``linear`` interpolated between samples (a sampled state:
    the trapezoid's error is second order in the sample spacing, the hold's first), the first
    value before the first sample and the last after the last."""
    t = np.asarray(times, dtype=float)
    v = np.asarray(values, dtype=float)
    fast = _aligned_means(t, v, t0, dt, n, linear)
    if fast is not None:
        return fast
    h = np.diff(t)
    slope = np.append(np.diff(v) / h, 0.0) if linear else np.zeros_like(v)
    cum = np.concatenate([[0.0], np.cumsum(v[:-1] * h + 0.5 * slope[:-1] * h**2)])

    def integral(x: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 1)
        before = x < t[0]
        d = x - t[k]
        out = cum[k] + v[k] * d + 0.5 * slope[k] * d**2
        return np.where(before, v[0] * (x - t[0]), out)

    edges = t0 + dt * np.arange(n + 1)
    return np.diff(integral(edges)) / dt


def _aligned_means(
    t: np.ndarray, v: np.ndarray, t0: float, dt: float, n: int, linear: bool
) -> np.ndarray | None:
    """:func:`step_means` by reshaping, where the samples are evenly spaced, a whole number of
    them to a step and the steps start on samples (a log at its rate: 50 samples of 1 ms to
    a 50 ms step); None otherwise."""
    if t.size < 2:
        return None
    h = (t[-1] - t[0]) / (t.size - 1)
    k = dt / h
    i0 = (t0 - t[0]) / h
    K, I0 = int(round(k)), int(round(i0))
    if K < 1 or abs(k - K) > 1e-9 * k or abs(i0 - I0) > 1e-6 or I0 < 0:
        return None
    if I0 + n * K > t.size:
        return None
    # (a sample a rounding off its grid instant, 2e-10 of a spacing at 1200 s, may fall in
    # the other step than the integral puts it: its share of a step mean moves by that much)
    if not np.all(np.abs(t - (t[0] + h * np.arange(t.size))) <= 1e-6 * h):
        return None
    seg = v[I0 : I0 + n * K]
    if linear:  # the trapezoid of each sample interval (the last value held past the end)
        nxt = v[I0 + n * K] if I0 + n * K < t.size else v[-1]
        seg = 0.5 * (seg + np.append(seg[1:], nxt))
    return seg.reshape(n, K).mean(axis=1)


class DecoupledModel:
    """The :class:`~counterfault.abduction.generic._Model` interface on the derived plant:
    ``run(worlds, extra)`` gives per world and bin the model's mean of each output channel,
    the increment of each substituted state, and the mean of each state in ``extra``."""

    def __init__(
        self,
        problem: Problem,
        drive: Any,
        bins: Any,
        channels: Sequence[str],
        pairs: Sequence[tuple[str, str]],
        gates: Sequence[tuple[str, Sequence[tuple[str, str]]]] = (),
    ):
        from counterfault.control.profiles import Held
        from counterfault.sensors.measurement import SensorConfig

        self.problem, self.bins, self.channels = problem, bins, tuple(channels)
        plant = problem.plant
        self.pairs = tuple(pairs)
        self.gates = tuple(gates)
        self.sub_sensors = {s for s, _ in self.pairs}
        self.outputs = tuple(c for c in self.channels if c not in self.sub_sensors)
        report = tuple(plant.estimation.report)
        kept = [s for s in plant.state_names if s not in {x for _, x in self.pairs}]
        self.means = tuple(
            dict.fromkeys([plant.sensor(c).signal for c in self.outputs] + list(report) + kept)
        )
        B, n = bins.B, bins.n
        self.calls = 0
        self.checked = False
        self._split: dict[str, tuple[float, np.ndarray]] = {}
        base = problem.sensors if problem.sensors is not None else SensorConfig()
        self.sensors = replace(base, noise=False)
        steps = max(STEPS_PER_BIN, math.ceil(B / MAX_STEP - 1e-9))
        while True:
            dt = B / steps
            if dt <= problem.dt * (1 + 1e-9):
                dt, steps = problem.dt, max(1, int(round(B / problem.dt)))
            self.dt = dt
            self.dplant = derived_plant(
                plant, self.pairs, self.means, dt, [g for g, _ in self.gates]
            )
            if self._stable() or dt <= problem.dt * (1 + 1e-9):
                break
            steps *= 2
        N = n * steps
        t_steps = problem.t0 + dt * np.arange(N)
        log = problem.log
        inputs = dict(drive.exogenous.inputs)
        for name, prof in list(inputs.items()):
            if isinstance(prof, Held):  # a logged input: its mean over each step
                inputs[name] = Held(t_steps, step_means(prof.times, prof.values, problem.t0, dt, N))
        for s, x in self.pairs:
            c = log.channels[s]
            inputs[x] = Held(t_steps, step_means(c.t, c.values, problem.t0, dt, N, linear=True))
        for g, via in self.gates:
            inputs[g] = Held(t_steps, gate_means(problem, g, via, problem.t0, dt, N))
        ctrls = []
        for ctl in drive.controllers:
            cmd = ctl.command
            ctrls.append(
                replace(
                    ctl, command=Held(t_steps, step_means(cmd.times, cmd.values, problem.t0, dt, N))
                )
            )
        self.controllers = ctrls
        self.exogenous = replace(drive.exogenous, inputs=inputs)

    def _stable(self) -> bool:
        from counterfault.sim.codegen import KernelSpec, reference_rhs
        from counterfault.sim.stability import stiff_modes

        p = dict(self.problem.nominal)
        u = {n: 0.0 for n in self.dplant.input_names}
        for name, prof in self.problem.profiles.items():
            if name in u:
                u[name] = float(prof(self.problem.t0))
        for s, x in self.pairs:
            c = self.problem.log.channels[s]
            u[x] = float(np.median(c.values))
        for g, _ in self.gates:
            u[g] = 0.0
        rhs = reference_rhs(KernelSpec(self.dplant))
        faults = {f.id: f.magnitude for f in self.problem.template.faults}
        modes = stiff_modes(self.dplant, rhs, p, faults, u)
        return not modes or self.dt <= modes[0].dt_max

    def _noise_power(self, params: Mapping[str, float], faults: Mapping[str, float]) -> dict:
        """Per substituted state, the integrated input-noise power at the reference point
        under these parameters (sum over inputs of (df/dx_m)^2 times the input's power)."""
        rhs, xv, u, power = self._ref
        names = self.problem.plant.state_names
        d = _derivatives(rhs, names, xv, params, faults, u, power)
        out = {x: 0.0 for _, x in self.pairs}
        for m, pw in power.items():
            for x in out:
                out[x] += d[m][names.index(x)] ** 2 * pw
        return out

    def scales(self, world: World) -> dict[str, np.ndarray]:
        """Per substituted sensor, the factor (fixed standard error / this world's) that
        turns the fixed-weight residual into this world's: the integrated input noise
        scales with the world's parameters, the edge samples' noise does not."""
        params = {**dict(self.problem.nominal), **dict(world.parameters)}
        faults = {f.id: f.magnitude for f in world.faults}
        pw = self._noise_power(params, faults)
        out = {}
        for s, x in self.pairs:
            edge, var = self._split[s]
            ratio = pw[x] / self._ref_power[x] if self._ref_power[x] > 0 else 1.0
            out[s] = np.sqrt((var + edge) / np.maximum(var * ratio + edge, 1e-300))
        return out

    def run(self, worlds: Sequence[World], extra: Sequence[str] = ()) -> dict[str, np.ndarray]:
        from counterfault.sim.engine import SimOptions, simulate

        subs = {x for _, x in self.pairs}
        ws = []
        for w in worlds:
            init = {k: v for k, v in (w.initial or {}).items() if k not in subs} or None
            ws.append(replace(w, initial=init))
        B, n = self.bins.B, self.bins.n
        opts = SimOptions(
            duration=n * B,
            dt=self.dt,
            record_rate=1.0 / B,
            t0=self.problem.t0,
            check_stability=not self.checked,
            # one block: the derived plant's steps are few (2.4e4 for 1200 s at 50 ms) and
            # each block costs ~1 ms of Python around the kernel
            block_seconds=n * B,
        )
        res = simulate(
            self.dplant,
            ws,
            controller=list(self.controllers),
            exogenous=self.exogenous,
            options=opts,
            sensors=self.sensors,
            nominal=self.problem.nominal,
        )
        self.checked = True
        self.calls += 1

        def edges(state: str) -> np.ndarray:
            j = res.channels.index(state)
            rec = res.records[:, j, :n]
            last = np.array([res.final(i)[state] for i in range(len(ws))])
            return np.concatenate([rec, last[:, None]], axis=1)

        out: dict[str, np.ndarray] = {}
        for c in self.outputs:
            out[f"{c}_meas"] = np.diff(edges(MEAN + self.problem.plant.sensor(c).signal)) / B
        scale = [self.scales(w) for w in worlds] if self._split else []
        for s, x in self.pairs:
            out[f"{s}_meas"] = np.diff(edges(INT + x))
            if scale:
                out[f"{s}_scale"] = np.array([sc[s] for sc in scale])
        for e in extra:
            out[e] = np.diff(edges(MEAN + e)) / B
        return out

    def increments(self, bins: Any) -> Any:
        """``bins`` with each substituted channel's measured increment over each bin and its
        standard error (see the module docstring), the output channels as they were."""
        return _increment_bins(self.problem, bins, self.pairs, self)


def _increment_bins(problem: Problem, bins: Any, pairs, model: DecoupledModel) -> Any:
    from counterfault.abduction.problem import _sensor_table
    from counterfault.sim.codegen import KernelSpec, reference_rhs

    plant, log = problem.plant, problem.log
    B, n = bins.B, bins.n
    sig, quanta = _sensor_table(plant, problem.sensors)
    edges_t = problem.t0 + B * np.arange(n + 1)
    mean, se, use = dict(bins.mean), dict(bins.sig), dict(bins.use)
    # the operating point of each bin: substituted states from the log, the others from
    # the start world's own bin means, the inputs from the replayed profiles
    start_world = World(
        "start",
        dict(problem.template.parameters),
        problem.template.faults,
        problem.template.interventions,
    )
    kept_means = model.run([start_world], extra=[s for s in model.means if s in plant.state_names])
    model.calls -= 1
    rhs = reference_rhs(KernelSpec(plant))
    params = {**dict(problem.nominal), **dict(problem.template.parameters)}
    faults = {f.id: f.magnitude for f in problem.template.faults}
    probe = np.unique(np.linspace(0, n - 1, min(n, 16)).round().astype(int))
    sub_state = {x: s for s, x in pairs}
    # each substituted input's sample variance (sigma^2 + q^2/12) and rate r, and its noise
    # power integrated over a bin, variance B / r
    var_of = {x: sig[s] ** 2 + quanta[s] ** 2 / 12.0 for x, s in sub_state.items()}
    rate = {x: log.channels[s].rate for x, s in sub_state.items()}
    power = {x: var_of[x] * B / rate[x] for x in sub_state}
    names = plant.state_names

    def point(b: int) -> tuple[np.ndarray, dict[str, float]]:
        """The operating point of bin ``b``: the substituted states' measured bin means (the
        fitted channels' own), the others the start world's, the inputs at mid-bin."""
        xv = np.array(
            [
                bins.mean[sub_state[st]][b] if st in sub_state else kept_means[st][0, b]
                for st in names
            ]
        )
        t = problem.t0 + B * (b + 0.5)
        u = {
            name: float(problem.profiles[name](t)) if name in problem.profiles else 0.0
            for name in plant.input_names
        }
        for ctl, a in zip(model.controllers, plant.actuators, strict=True):
            u[a] = float(ctl.command(t))
        return xv, u

    dfdx = {x: {m: np.zeros(len(probe)) for m in sub_state} for x in sub_state}
    for q, b in enumerate(probe):
        xv, u = point(int(b))
        d = _derivatives(rhs, names, xv, params, faults, u, sub_state)
        for m in sub_state:
            for x in sub_state:
                dfdx[x][m][q] = d[m][names.index(x)]
    # the reference point of the per-world noise scale (run: a world's parameters scale the
    # integrated input noise, e.g. by 1/L; a fixed weight would let the fit shrink its
    # residuals by inflating L)
    xv, u = point(int(probe[len(probe) // 2]))
    model._ref = (rhs, xv, u, power)
    model._ref_power = model._noise_power(params, faults)
    for x, s in sub_state.items():
        c = log.channels[s]
        j = np.clip(np.round((edges_t - c.t[0]) * c.rate).astype(np.int64), 0, len(c) - 1)
        near = np.abs(c.t[j] - edges_t) <= 0.5 / c.rate + 1e-9
        y = c.values[j]
        mean[s] = np.diff(y)
        use[s] = near[:-1] & near[1:]
        edge = 2.0 * (sig[s] ** 2 + quanta[s] ** 2 / 12.0)
        var = np.zeros(n)
        for m in sub_state:
            var += np.interp(np.arange(n), probe, dfdx[x][m]) ** 2 * var_of[m] * B / rate[m]
        se[s] = np.sqrt(np.maximum(var + edge, 1e-300))
        model._split[s] = (edge, var)
    return replace(bins, mean=mean, sig=se, use=use)


def _derivatives(rhs, names, xv, params, faults, u, wrt) -> dict[str, np.ndarray]:
    """Per state ``m`` in ``wrt``, the derivative of the right-hand side (every state's
    equation) with respect to ``m`` at ``xv`` (forward difference, step 1e-6 relative)."""
    f0 = np.asarray(rhs(xv, params, faults, u))
    out = {}
    for m in wrt:
        i = names.index(m)
        h = 1e-6 * max(abs(xv[i]), 1.0)
        xp = xv.copy()
        xp[i] += h
        out[m] = (np.asarray(rhs(xp, params, faults, u)) - f0) / h
    return out


def check_log_rate(problem: Problem, pairs: Sequence[tuple[str, str]]) -> None:
    """Refuse a substituted channel sampled too slowly to carry its bin's increment."""
    for s, _ in pairs:
        c = problem.log.channels[s]
        if len(c) < 2 or c.rate * problem.bin_width < 2:
            raise AbductionError(
                f"{problem.log.source}: channel {s!r} has {len(c)} samples at"
                f" {c.rate:.6g} Hz; the decoupled fit needs several per bin of"
                f" {problem.bin_width:g} s"
            )
