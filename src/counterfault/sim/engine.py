"""The simulator: builds the batch arrays from worlds and steps them through the kernel.

Exogenous inputs (reference, load, ambient, measurement noise) are produced here once per block
and handed to every world of the batch: worlds provably share them because there is only one
copy.  The run advances in blocks (1-5 s of simulated time, ~4e6 world-steps), which bounds
memory (noise and inputs for one block only), gives progress, and lets a run start from any
state and any time.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from counterfault.control.controller import Controller, LoopGains, OpenLoop, PIController
from counterfault.control.profiles import Constant, Profile
from counterfault.scm.interventions import ReplaceMechanism, SetParameter, SetVariable, World
from counterfault.scm.model import Plant
from counterfault.sensors.measurement import NoiseStreams, SensorConfig
from counterfault.sim.codegen import (
    KernelSpec,
    Reduction,
    Replacement,
    Slot,
    kernel,
    reference_rhs,
    vector_lanes,
)
from counterfault.sim.divergence import check_block, check_inputs
from counterfault.sim.memory import check_memory
from counterfault.sim.result import BatchResult
from counterfault.sim.stability import StabilityError, check_dt
from counterfault.units import ZERO_C


@dataclass(frozen=True)
class Exogenous:
    """Exogenous inputs shared by all worlds.

    ``reference`` is the first loop's reference (for the motor: the angle [rad]);
    ``references`` maps the controlled sensor of any loop to its own reference (a loop not
    named there follows ``reference``).  ``inputs`` maps each plant input no controller drives
    to its profile.  ``load`` and ``ambient`` [K] feed the inputs the plant declares in those
    roles (``Plant.roles``; ``inputs`` wins); a plant without the role ignores them.
    """

    reference: Profile = Constant(0.0)
    load: Profile = Constant(0.0)
    ambient: Profile = Constant(25.0 + ZERO_C)
    inputs: Mapping[str, Profile] = field(default_factory=dict)
    references: Mapping[str, Profile] = field(default_factory=dict)

    def profiles(self, plant: Plant) -> dict[str, Profile]:
        """Profile of every exogenous input of ``plant``; a missing one is an error."""
        by_role = {"load": self.load, "ambient": self.ambient}
        given = {inp: by_role[role] for role, inp in plant.roles.items()}
        given.update(self.inputs)
        unknown = [k for k in self.inputs if k not in plant.exogenous_inputs]
        if unknown:
            raise ValueError(
                f"exogenous inputs {unknown} are not inputs of {plant.name} that a profile feeds;"
                f" those are: {list(plant.exogenous_inputs)}"
            )
        out = {}
        for name in plant.exogenous_inputs:
            if name not in given:
                raise ValueError(f"no profile for input {name!r} of {plant.name}")
            out[name] = given[name]
        return out

    def loop_references(self, plant: Plant) -> list[Profile]:
        """The reference of each of ``plant``'s loops, in loop order."""
        sensors = [lp.sensor for lp in plant.loops]
        unknown = [k for k in self.references if k not in sensors]
        if unknown:
            raise ValueError(
                f"references: {unknown} are not controlled sensors of {plant.name};"
                f" those are: {sensors}"
            )
        return [self.references.get(s, self.reference) for s in sensors]


@dataclass(frozen=True)
class SimOptions:
    """Integration and storage settings.

    ``dt`` [s] is the RK4 step; every sampling period must be a whole number of steps.
    ``record_rate`` [Hz] stores true states, inputs and measurements (None: store nothing,
    only the streamed reductions).  ``hold`` names algebraic variables evaluated once per step
    instead of at each RK4 stage.  ``t0`` [s] is the start time (a run may start anywhere).
    ``block_seconds`` [s] is the simulated time the kernel steps per call (inputs and noise are
    made a block at a time, progress is reported after each); None (default) picks it from
    the batch: about :data:`BLOCK_WORLD_STEPS` world-steps a block, and at least 1 s of
    simulated time and at most 5 s.  The bits do not depend on it.
    ``saturated_variant`` lets the kernel try each step with exp() at +0 and tanh() at +-1
    first where every argument is past its saturation (x < -708, |x| >= 19.1), then with
    tanh() alone, falling back to the full step otherwise: a speed-up only, the bits are the
    same; False (for checks) always runs the full step.
    ``fold_absent`` compiles the step without the terms of faults that are +0.0 in every world
    of the call (:mod:`counterfault.sim.fold`; the bits are the same): True always, False
    never, None (default) where the call is long enough to repay a compile of its own
    (:data:`FOLD_MIN_WORLD_STEPS`).
    """

    duration: float
    dt: float = 1e-4
    record_rate: float | None = 1000.0
    check_stability: bool = True
    allow_unstable: bool = False
    hold: frozenset[str] = frozenset()
    t0: float = 0.0
    chunk: int = 32
    block_seconds: float | None = None
    saturated_variant: bool = True
    fold_absent: bool | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a finite number > 0 s, got {self.duration!r}")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 1.0):
            raise ValueError(f"dt must be a finite number in (0, 1] s, got {self.dt!r}")
        if self.record_rate is not None and not (
            math.isfinite(self.record_rate) and self.record_rate > 0
        ):
            raise ValueError(
                f"record_rate must be a finite number > 0 Hz (or None), got {self.record_rate!r}"
            )
        if self.block_seconds is not None and not (
            math.isfinite(self.block_seconds) and self.block_seconds > 0
        ):
            raise ValueError(
                f"block_seconds must be a finite number > 0 s (or None), got {self.block_seconds!r}"
            )
        if not (math.isfinite(self.t0) and self.t0 >= 0):
            raise ValueError(f"t0 must be a finite number >= 0 s, got {self.t0!r}")
        object.__setattr__(self, "hold", frozenset(self.hold))


def _divisor(rate: float, dt: float, what: str) -> int:
    ratio = 1.0 / (rate * dt) if rate * dt > 0 else math.inf
    if not ratio <= 2**53:  # a period beyond any run (or a rate so small it overflows)
        raise ValueError(
            f"{what}: the sampling period 1/{rate:g} Hz is not a whole number of steps of"
            f" dt = {dt:g} s (it is too long to count in steps)"
        )
    d = int(round(ratio))
    if d < 1 or abs(ratio - d) > 1e-6 * ratio:
        k = max(1, math.ceil(ratio))  # the nearest rate at or below the one asked for
        raise ValueError(
            f"{what}: the sampling period 1/{rate:g} Hz is not a whole number of steps of"
            f" dt = {dt:g} s; a rate of 1/(k dt) for a whole k is, e.g. {1 / (k * dt):g} Hz"
            f" (every {k} step{'s' if k > 1 else ''})"
        )
    return d


@dataclass
class Batch:
    """The arrays a kernel call reads (one column per world)."""

    spec: KernelSpec
    X: np.ndarray
    P: np.ndarray
    FM: np.ndarray
    FT0: np.ndarray
    FT1: np.ndarray
    OV: np.ndarray
    OT0: np.ndarray
    OT1: np.ndarray
    grp: np.ndarray
    stiffest: list[float] = field(default_factory=list)


def build_batch(
    plant: Plant,
    worlds: Sequence[World],
    exo: Exogenous,
    options: SimOptions,
    reductions: Sequence[Reduction] = (),
    symptom_params: Sequence[str] = (),
    actuator0: Mapping[str, float] | None = None,
) -> Batch:
    """Validate the worlds, derive the kernel structure and fill the per-world arrays.

    ``actuator0`` maps an actuator to its value at t0 (the controller's initial command,
    default 0): the plant's initial-state rules and the dt check read it."""
    if not worlds:
        raise ValueError("no worlds to simulate")
    names = [w.name for w in worlds]
    if len(set(names)) != len(names):
        raise ValueError(f"world names must be unique, got {names}")
    for w in worlds:
        w.validate(plant)
    slots: list[Slot] = []
    reps: list[Replacement] = []
    kind_of = {n: "state" for n in plant.state_names}
    kind_of.update({n: "algebraic" for n in plant.algebraic_names})
    kind_of.update({n: "input" for n in plant.input_names})
    for w in worlds:
        for iv in w.interventions:
            if isinstance(iv, SetVariable):
                s = Slot(iv.variable, kind_of[iv.variable])
            elif isinstance(iv, SetParameter):
                if iv.permanent:
                    continue  # a plain parameter value: folded into P, no slot
                s = Slot(iv.parameter, "parameter")
            elif isinstance(iv, ReplaceMechanism):
                r = Replacement(iv.variable, iv.expr)
                if r not in reps:
                    reps.append(r)
                continue
            else:  # pragma: no cover
                raise TypeError(iv)
            if s not in slots:
                slots.append(s)
    unknown_hold = [h for h in options.hold if h not in plant.algebraic_names]
    if unknown_hold:
        raise ValueError(f"hold: {unknown_hold} are not algebraic variables of {plant.name}")
    spec = KernelSpec(
        plant,
        slots=tuple(slots),
        replacements=tuple(reps),
        hold=frozenset(options.hold),
        reductions=tuple(reductions),
        symptom_params=tuple(symptom_params),
        saturated_variant=options.saturated_variant,
    )
    W = len(worlds)
    nx, npar, nf = len(plant.states), len(plant.parameters), len(plant.faults)
    no = max(1, len(slots) + len(reps))
    X = np.zeros((nx, W))
    P = np.zeros((npar, W))
    FM = np.zeros((nf, W))
    FT0 = np.zeros((nf, W))
    FT1 = np.full((nf, W), np.inf)
    OV = np.zeros((no, W))
    OT0 = np.full((no, W), np.inf)
    OT1 = np.full((no, W), np.inf)
    grp = np.array([w.group for w in worlds], dtype=np.int64)
    t0 = options.t0
    u0 = {name: float(prof(t0)) for name, prof in exo.profiles(plant).items()}
    u0.update({a: float((actuator0 or {}).get(a, 0.0)) for a in plant.actuators})
    rhs = reference_rhs(spec)
    fidx = {f: i for i, f in enumerate(plant.fault_ids)}
    stiffest: list[float] = []
    for c, w in enumerate(worlds):
        params = dict(w.parameters)
        for iv in w.interventions:
            if isinstance(iv, SetParameter) and iv.permanent:
                params[iv.parameter] = float(iv.value)
        for i, n in enumerate(plant.parameter_names):
            P[i, c] = params[n]
        for f in w.faults:
            FM[fidx[f.id], c] = f.magnitude
            FT0[fidx[f.id], c] = f.start
            FT1[fidx[f.id], c] = f.end
        for iv in w.interventions:
            if isinstance(iv, SetVariable):
                j = slots.index(Slot(iv.variable, kind_of[iv.variable]))
                OV[j, c], OT0[j, c], OT1[j, c] = iv.value, iv.start, iv.end
            elif isinstance(iv, SetParameter) and not iv.permanent:
                j = slots.index(Slot(iv.parameter, "parameter"))
                OV[j, c], OT0[j, c], OT1[j, c] = iv.value, iv.start, iv.end
            elif isinstance(iv, ReplaceMechanism):
                j = len(slots) + reps.index(Replacement(iv.variable, iv.expr))
                OT0[j, c], OT1[j, c] = iv.start, iv.end
        init = dict(w.initial or {})
        bad = [k for k in init if k not in plant.state_names]
        if bad:
            raise ValueError(f"world {w.name!r}: initial state names {bad} are not states")
        for i, s in enumerate(plant.state_names):
            X[i, c] = float(init[s]) if s in init else plant.initial[s](params, u0)
        if options.check_stability:
            fm = {f.id: f.magnitude for f in w.faults}
            variants = [params]
            for iv in w.interventions:
                if isinstance(iv, SetParameter) and not iv.permanent:
                    variants.append({**params, iv.parameter: float(iv.value)})
            for pv in variants:
                try:
                    mode = check_dt(plant, rhs, options.dt, w.name, pv, fm, u0)
                    stiffest.append(mode.dt_max)
                except StabilityError as exc:
                    if not options.allow_unstable:
                        raise
                    warnings.warn(str(exc), RuntimeWarning, stacklevel=3)
    # no parameter holds -0.0 (a kernel with absent faults folded relies on it: sim.fold)
    P += 0.0
    return Batch(spec, X, P, FM, FT0, FT1, OV, OT0, OT1, grp, stiffest)


#: world-steps a block holds by default (``SimOptions.block_seconds``): each block costs
#: ~0.7 ms of Python around the kernel call (its inputs checked, its states checked, the
#: call dispatched), which is 30 % of a one-world block of 1 s and 8 % of a 32-world one;
#: 4e6 world-steps are ~0.1 s of stepping.  At most 5 s: the inputs of two blocks are in memory
#: at once (~3 MB each for one noise group at 5 s), and a 1200 s run reports progress 240 times
BLOCK_WORLD_STEPS = 4_000_000


#: world-steps from which a call folds its absent faults out of the step by default
#: (``SimOptions.fold_absent``).  A folded kernel is compiled once per structure and fault set
#: (5-15 s, then cached on disk) and saves 15-40 % of the stepping; calls of this size (several
#: seconds of stepping: an ``explain --log`` posterior batch is 8.4e8, an abduction study run
#: 3.8e8) repay it, while a 6-world comparison of the 1200 s scenario (7.2e7), which
#: ``counterfault reproduce all`` runs once on a fresh machine, keeps the kernel it shares
FOLD_MIN_WORLD_STEPS = 100_000_000


def folds_by_default(n_worlds: int, options: SimOptions) -> bool:
    """Whether a call of ``n_worlds`` with ``options`` folds its absent faults
    (``options.fold_absent``, or the size rule of :data:`FOLD_MIN_WORLD_STEPS`): what a
    warm-up needs to know to compile the kernel that the call will use."""
    if options.fold_absent is not None:
        return options.fold_absent
    return n_worlds * int(round(options.duration / options.dt)) >= FOLD_MIN_WORLD_STEPS


def absent_faults(plant: Plant, batch: Batch, t_first: float, t_end: float) -> frozenset[str]:
    """Faults whose magnitude is +0.0 in every world at every step in [t_first, t_end]: the
    magnitude is +0.0 itself, or the fault's window lies outside the call."""
    fm, t0, t1 = batch.FM, batch.FT0, batch.FT1
    off = ((fm == 0.0) & ~np.signbit(fm)) | (t0 >= t1) | (t1 <= t_first) | (t0 > t_end)
    return frozenset(f for i, f in enumerate(plant.fault_ids) if off[i].all())


#: smallest chunk of worlds worth a thread of its own (see _layout)
MIN_PARALLEL_CHUNK = 16


def _layout(n_worlds: int, max_chunk: int) -> tuple[int, np.ndarray]:
    """(padded world count, chunk edges): whole vectors only, parallel only where it pays.

    A batch of 6 worlds would otherwise run 4 in the vector loop and 2 in its slow scalar
    remainder (with 4 lanes); padded to whole vectors (``vector_lanes()``) it runs as full
    vectors only.  Padding worlds are copies of the last one; a world's bits do not depend on
    its lane, so they change nothing and are dropped from the result.  Chunk ``c`` holds worlds
    ``edges[c]:edges[c + 1]``.  Chunks handed to different threads hold at least 16 worlds and
    whole cache lines (8 doubles) of rows that start on a line (:func:`_line_aligned`):
    otherwise the threads write the same cache lines of the state arrays at every step (false
    sharing) and two threads run slower than one.  Each thread's share is cut into chunks of at
    most ``max_chunk`` worlds (as equal as whole lines allow), and one thread too takes a large
    batch in such chunks, one after the other: a chunk's rows of the ~40 arrays a step reads
    then stay in the L1 cache (chunks of 32 measured faster than 64 with two threads,
    docs/performance.md).
    """
    import numba

    if n_worlds <= 1:
        return n_worlds, np.array([0, n_worlds], dtype=np.int64)
    lanes = vector_lanes()
    padded = -(-n_worlds // lanes) * lanes
    threads = max(1, numba.get_num_threads())
    if padded < 2 * MIN_PARALLEL_CHUNK:
        return padded, np.array([0, padded], dtype=np.int64)
    if threads == 1:
        step = max(lanes, max_chunk // lanes * lanes)
        return padded, np.append(np.arange(0, padded, step, dtype=np.int64), padded)
    # threads: every chunk whole cache lines wide (the rows start on one: _line_aligned)
    g = max(lanes, CACHE_LINE // 8)
    padded = -(-n_worlds // g) * g
    units = padded // g
    per_thread = -(-units // threads) * g
    pieces = threads * -(-per_thread // max(g, max_chunk))
    pieces = max(1, min(pieces, units // (MIN_PARALLEL_CHUNK // g)))
    sizes = [units // pieces + (1 if k < units % pieces else 0) for k in range(pieces)]
    return padded, np.concatenate([[0], np.cumsum(sizes) * g]).astype(np.int64)


#: bytes of a cache line: the per-world arrays the kernel writes start on one
CACHE_LINE = 64


def _line_aligned(a: np.ndarray) -> np.ndarray:
    """A C-contiguous float64 copy of ``a`` whose data start on a cache line.

    Chunks of worlds on different threads write neighbouring columns of the same rows (states,
    measurements, commands, reductions) at every step.  Where a row's data do not start on a
    cache line (numpy aligns to 16 bytes), the line at a chunk boundary holds worlds of two
    threads and bounces between their caches at every write: the 70-world batch of
    ``explain --log`` in two chunks of 40 ran 1.8x slower than on one thread.  With the rows
    aligned and chunk boundaries on whole lines (:func:`_layout`), no line is shared.
    """
    n = a.size
    buf = np.empty(n + CACHE_LINE // 8)
    off = (-buf.ctypes.data % CACHE_LINE) // 8
    out = buf[off : off + n].reshape(a.shape)
    out[...] = a
    return out


def _pad(batch: Batch, width: int) -> None:
    for name in ("X", "P", "FM", "FT0", "FT1", "OV", "OT0", "OT1", "grp"):
        a = getattr(batch, name)
        extra = np.repeat(a[..., -1:], width - a.shape[-1], axis=-1)
        setattr(batch, name, np.ascontiguousarray(np.concatenate([a, extra], axis=-1)))


def _check_distinct(written: Sequence[np.ndarray], read: Sequence[np.ndarray]) -> None:
    """The kernel declares its array arguments ``noalias`` (mathfn.arrays_do_not_alias): none
    that it writes may share memory with another argument."""
    every = list(written) + list(read)
    for a in written:
        for b in every:
            if a is not b and np.may_share_memory(a, b):
                raise RuntimeError("kernel arguments overlap in memory (internal error)")


def _controllers(
    plant: Plant, controller: Controller | Sequence[Controller] | None
) -> list[Controller]:
    """One controller per loop of ``plant`` (a single one closes every loop)."""
    if controller is None:
        controller = PIController()
    if isinstance(controller, (PIController, OpenLoop)):
        return [controller] * len(plant.loops)
    ctrls = list(controller)
    if len(ctrls) != len(plant.loops):
        raise ValueError(
            f"{plant.name} has {len(plant.loops)} loop(s) ({list(plant.actuators)}), got"
            f" {len(ctrls)} controllers"
        )
    return ctrls


def _initial_commands(plant: Plant, ctrls: Sequence[Controller]) -> dict[str, float]:
    """Each actuator's value at t0 (its controller's ``u0``, default 0)."""
    return {a: c.initial_command for a, c in zip(plant.actuators, ctrls, strict=True)}


def _controller_state(plant: Plant, CI: np.ndarray, U: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """The first loop's integrator and command, and every loop's by actuator name."""
    out = {"integrator": CI[0, :n].copy(), "command": U[0, :n].copy()}
    for li, a in enumerate(plant.actuators):
        out[f"integrator:{a}"] = CI[li, :n].copy()
        out[f"command:{a}"] = U[li, :n].copy()
    return out


def simulate(
    plant: Plant,
    worlds: Sequence[World],
    *,
    controller: Controller | Sequence[Controller] | None = None,
    exogenous: Exogenous | None = None,
    options: SimOptions,
    sensors: SensorConfig | None = None,
    seeds: Sequence[int] = (0,),
    reductions: Sequence[Reduction] = (),
    symptom_params: Mapping[str, float] | None = None,
    nominal: Mapping[str, float] | None = None,
    progress: Callable[[int, int], None] | None = None,
    record_worlds: int | None = None,
) -> BatchResult:
    """Simulate ``worlds`` together; they share exogenous inputs and noise (per group).

    ``controller`` closes every loop of the plant, or one controller per loop (in
    ``plant.loops`` order).  ``nominal`` are the controller's design parameters (feed-forward
    gains); by default the first world's.  ``seeds[g]`` seeds noise group ``g``.
    ``progress(done, total)`` is called after each block with step counts.  With
    ``options.record_rate`` set, the first ``record_worlds`` worlds are recorded (default:
    all); the others cost no memory for it, and their bits are the same either way.
    """
    ctrls = _controllers(plant, controller)
    exo = exogenous if exogenous is not None else Exogenous()
    sensors = sensors if sensors is not None else SensorConfig()
    sp = dict(symptom_params or {})
    batch = build_batch(
        plant, worlds, exo, options, reductions, list(sp), _initial_commands(plant, ctrls)
    )
    W_real = len(worlds)
    n_recw = W_real if record_worlds is None else record_worlds
    if (
        isinstance(n_recw, bool)
        or not isinstance(n_recw, (int, np.integer))
        or not 0 <= n_recw <= W_real
    ):
        raise ValueError(
            f"record_worlds must be an integer in [0, {W_real}] (the number of worlds),"
            f" got {record_worlds!r}"
        )
    n_recw = int(n_recw)
    W, edges = _layout(W_real, options.chunk)
    if W > W_real:
        _pad(batch, W)
    ngroups = int(batch.grp.max()) + 1
    if len(seeds) < ngroups:
        raise ValueError(f"{ngroups} noise groups need {ngroups} seeds, got {len(seeds)}")
    dt = options.dt
    sens = list(plant.sensors)
    divs = [_divisor(s.rate, dt, f"sensor {s.name!r}") for s in sens]
    ctrl_div = divs[[s.name for s in sens].index(plant.controlled)]  # loops share one rate
    rec_div = _divisor(options.record_rate, dt, "record_rate") if options.record_rate else 0
    all_divs = divs + [ctrl_div] + ([rec_div] if rec_div else [])
    lcm = 1
    for d in all_divs:
        lcm = lcm * d // math.gcd(lcm, d)
    k_start = int(round(options.t0 / dt))
    if k_start % lcm:
        raise ValueError(f"t0 = {options.t0!r} s must be a multiple of {lcm * dt:g} s")
    n_total = int(round(options.duration / dt))
    # block length: ~block_seconds, a multiple of every divisor, noise buffer <= ~32 MB (two
    # blocks' inputs are in memory at once when the next one is made ahead)
    per_step_noise = ngroups * len(sens) * 8
    max_steps = max(lcm, int(32e6 / per_step_noise) // lcm * lcm)
    block_s = options.block_seconds
    if block_s is None:
        block_s = min(5.0, max(1.0, BLOCK_WORLD_STEPS / W * dt))
    block = max(lcm, min(max_steps, int(round(block_s / dt)) // lcm * lcm))

    noms = dict(nominal) if nominal is not None else dict(worlds[0].parameters)
    CP = np.ascontiguousarray(
        np.stack([c.gains(lp, noms).row() for c, lp in zip(ctrls, plant.loops, strict=True)])
    )
    offsets = {}
    for lp in plant.loops:
        sig = plant.sensor(lp.sensor).signal
        if sig in plant.state_names:
            offsets[lp.sensor] = float(batch.X[plant.state_names.index(sig), 0])
    SENS = sensors.table(plant, offsets)
    SP = np.array([sp[k] for k in sp] or [0.0])
    DIV = np.array(divs + [ctrl_div, rec_div], dtype=np.int64)
    streams = NoiseStreams(list(seeds)[:ngroups], len(sens))
    noisy = bool(np.any(SENS[:, 0] > 0.0))
    acc = np.zeros((max(1, len(reductions)), W))
    for i, r in enumerate(reductions):
        acc[i] = -np.inf if r.kind == "max" else 0.0
    n_rec = (n_total + rec_div - 1) // rec_div if rec_div else 0
    channels = batch.spec.record_channels
    if rec_div:
        check_memory(n_recw, len(channels), n_rec)  # before allocating: refused with figures
    # the kernel records the worlds below REC.shape[0]; with nothing to record it writes none
    REC = np.zeros((n_recw, len(channels), n_rec)) if rec_div else np.zeros((1, len(channels), 1))
    nl = len(plant.loops)
    Y = _line_aligned(np.zeros((len(sens), W)))
    # each loop starts at its initial command and integrator (0 unless the controller says
    # otherwise); a bumpless start sets the integrator at the first control tick (CP_first)
    U = _line_aligned(np.repeat([[c.initial_command] for c in ctrls], W, axis=1))
    CI = _line_aligned(np.repeat([[c.initial_integrator] for c in ctrls], W, axis=1))
    CP_first = CP
    CP = CP_first.copy()
    CP[:, LoopGains.index("bumpless")] = 0.0
    batch.X = _line_aligned(batch.X)
    acc = _line_aligned(acc)
    nz_len = block // min(divs)
    exo_inputs = list(plant.exogenous_inputs)
    profiles = exo.profiles(plant)
    refs = exo.loop_references(plant)
    if folds_by_default(W_real, options):
        t_first, t_end = k_start * dt, (k_start + n_total) * dt
        absent = absent_faults(plant, batch, t_first, t_end)
        if absent:
            batch.spec = dataclasses.replace(batch.spec, absent=absent)
    mod = kernel(batch.spec)
    # One chunk, or one thread: the chunks are called from here, one after the other, without
    # a parallel region (no thread pool whose idle threads would spin), so that several
    # simulate() calls may run at once on threads of their own (numba.set_num_threads(1) in
    # each: attribution.coalitions) whatever the threading layer
    import numba

    in_turn = len(edges) == 2 or numba.get_num_threads() == 1
    spans = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    ols = [c.command if isinstance(c, OpenLoop) else None for c in ctrls]

    def inputs(done: int) -> tuple[np.ndarray, ...]:
        """The exogenous inputs of the block starting ``done`` steps in: they depend on time
        and the noise streams only, never on the state, so they can be made ahead."""
        n = min(block, n_total - done)
        k0 = k_start + done
        t_steps = (k0 + np.arange(n)) * dt
        EXO = np.empty((max(1, len(exo_inputs)), n))
        for i, name in enumerate(exo_inputs):
            EXO[i] = profiles[name](t_steps)
        nt = (n + ctrl_div - 1) // ctrl_div
        t_ticks = (k0 + ctrl_div * np.arange(nt)) * dt
        REF = np.ascontiguousarray(np.stack([np.stack(r.evaluate(t_ticks)) for r in refs]))
        OL = np.ascontiguousarray(
            np.stack([ol(t_ticks) if ol is not None else np.zeros(nt) for ol in ols])
        )
        NZ = np.zeros((ngroups, len(sens), nz_len))
        if noisy:  # with every sigma 0 the samples are multiplied by 0: none is drawn
            streams.block([(n + d - 1) // d for d in divs], NZ)
        return EXO, REF, OL, NZ

    # With more than one block, the next block's inputs (noise above all: ~10 ns a sample)
    # are made on a helper thread while the kernel, which releases the GIL, runs this one.
    # The streams are still drawn in block order, so the samples are the same either way.
    # (the per-block inputs EXO, REF, OL, NZ are fresh arrays)
    _check_distinct(
        (batch.X, Y, U, CI, acc, REC),
        (batch.P, batch.FM, batch.FT0, batch.FT1, batch.OV, batch.OT0, batch.OT1, batch.grp)
        + (SENS, SP, CP, CP_first, DIV),
    )
    ahead = ThreadPoolExecutor(1, "counterfault-inputs") if n_total > block else None
    pending = ahead.submit(inputs, 0) if ahead is not None else None
    done = 0
    rec_j = 0
    names = [w.name for w in worlds]
    loop_values = {}  # each loop's controller values, one entry per world
    for li, a in enumerate(plant.actuators):
        suffix = "" if nl == 1 else f" ({a})"
        loop_values[f"integrator{suffix}"] = CI[li]
        loop_values[f"command{suffix}"] = U[li]
    try:
        while done < n_total:
            n = min(block, n_total - done)
            k0 = k_start + done
            if ahead is not None and pending is not None:
                EXO, REF, OL, NZ = pending.result()
                nxt = done + n
                pending = ahead.submit(inputs, nxt) if nxt < n_total else None
            else:
                EXO, REF, OL, NZ = inputs(done)
            check_inputs(exo_inputs, list(EXO[: len(exo_inputs)]), k0 * dt, dt)
            check_inputs(["reference", "command"], [REF, OL], k0 * dt, ctrl_div * dt)
            args = (
                batch.X,
                batch.P,
                batch.FM,
                batch.FT0,
                batch.FT1,
                batch.OV,
                batch.OT0,
                batch.OT1,
                batch.grp,
                EXO,
                REF,
                OL,
                NZ,
                SENS,
                Y,
                U,
                CI,
                acc,
                REC,
                SP,
                CP_first if done == 0 else CP,
                DIV,
                k0,
                n,
                dt,
                rec_j,
            )
            if W == 1:
                mod._chunk1(*args, 0, W)  # scalar code with early returns, same bits
            elif in_turn:
                for a, b in spans:
                    mod._chunk(*args, a, b)
            else:
                mod.advance(*args, edges)
            done += n
            j0 = rec_j
            if rec_div:
                rec_j += (n + rec_div - 1) // rec_div
            check_block(
                names,
                plant.state_names,
                batch.X,
                loop_values,
                (k0 * dt, (k0 + n) * dt),
                REC[:, :, j0:rec_j] if rec_div else None,
                (k_start + rec_div * np.arange(j0, rec_j)) * dt if rec_div else None,
            )
            if progress is not None:
                progress(done, n_total)
    finally:
        if ahead is not None:
            ahead.shutdown(cancel_futures=True)
    rec_t = (k_start + rec_div * np.arange(n_rec)) * dt if rec_div else np.zeros(0)
    # the exogenous inputs are shared by every world: not stored per world, but evaluated
    # on demand (BatchResult.shared) exactly as the kernel saw them
    exo_channels = {name: profiles[name] for name in exo_inputs}
    sample_counts = {s.name: (n_total + d - 1) // d for s, d in zip(sens, divs, strict=True)}
    sample_counts["control"] = (n_total + ctrl_div - 1) // ctrl_div
    return BatchResult(
        plant=plant,
        worlds=tuple(worlds),
        dt=dt,
        t0=options.t0,
        duration=n_total * dt,
        channels=channels,
        time=rec_t,
        records=REC if rec_div else None,
        exogenous_channels=exo_channels,
        reference=exo.reference,
        control_divisor=ctrl_div,
        reductions={r.name: acc[i, :W_real].copy() for i, r in enumerate(reductions)},
        sample_counts=sample_counts,
        final_state={s: batch.X[i, :W_real].copy() for i, s in enumerate(plant.state_names)},
        controller_state=_controller_state(plant, CI, U, W_real),
        stiffest_dt_max=min(batch.stiffest) if batch.stiffest else math.nan,
        closed_loop=not isinstance(ctrls[0], OpenLoop),
        loop_references={lp.sensor: r for lp, r in zip(plant.loops, refs, strict=True)},
    )
