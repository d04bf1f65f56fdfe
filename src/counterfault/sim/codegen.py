"""Kernel generator: one compiled RK4 + sensors + controller + reductions loop per structure.

The *structure* of a batch (plant mechanisms, which targets carry ``do()`` slots or replaced
mechanisms, which reductions are streamed) decides the source code; everything else (parameter
values, fault magnitudes and windows, override values and windows, gains, noise, inputs) is
runtime data.  So changing a fault's magnitude never recompiles, while a structural change
compiles once and is cached on disk by the hash of the generated source (Numba's file cache
needs a real module, which is why the source is written out rather than exec'd).

Worlds are the innermost loop over contiguous arrays (``X[state, world]``), so the RK4 body
vectorises across worlds; chunks of worlds run in parallel with ``prange``.  No ``fastmath``:
a world's bits must not depend on its lane or its neighbours (negative controls are compared
bit for bit).  What fastmath would have bought is written out instead, the same in every lane:
fused multiply-adds as explicit ``fma`` calls (``a*b + c`` in mechanisms is contracted here, by
a fixed rule), divisions by step constants as multiplications by reciprocals computed once.
The kernel also asks LLVM for 512-bit vectors where the CPU has AVX-512, promises that its
array arguments do not overlap (no run-time overlap checks before each loop), tries each step
first with ``exp`` and ``tanh`` at their saturated values (:mod:`counterfault.sim.saturation`)
and leaves out the terms of faults absent from every world of the call
(:mod:`counterfault.sim.fold`): speed-ups whose bits are the full step's.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import os
import sys
import textwrap
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType

from counterfault.control.controller import LoopGains
from counterfault.scm.expr import Expression
from counterfault.scm.model import Plant
from counterfault.sim.fold import fold_lines
from counterfault.sim.mathfn import COMPILED, REFERENCE, host_has_avx512
from counterfault.sim.saturation import SATURABLE, saturate_lines

KERNEL_FORMAT = 15  # bump when the generated layout changes (mathfn changes are hashed in)

#: Expression functions of the one-world chunk function: the same bits, with early returns.
SCALAR = {**COMPILED, "exp": "fexp_b", "tanh": "ftanh_b"}

#: Steps that use the full RK4 body after the saturated variant missed (see generate_source).
SAT_BACKOFF = 64


@functools.cache
def vector_lanes() -> int:
    """Doubles per SIMD vector of the compiled world loop: 8 with AVX-512, else 4 (AVX2).

    With AVX-512 the generated kernel asks LLVM for 512-bit vectors (see
    :func:`counterfault.sim.mathfn.prefer_wide_vectors`).
    """
    return 8 if host_has_avx512() else 4


@dataclass(frozen=True)
class Reduction:
    """A streamed reduction, accumulated in the kernel at each sample of ``when``.

    ``when`` is a sensor name or ``"control"`` (controller ticks).  ``expr`` and ``mask`` may
    read ``<sensor>_meas`` (the last measured value), state names (the true state), ``ref``
    (reference angle), ``err`` (ref minus the controlled measurement), ``u_cmd`` (actuator
    command) and symptom parameters (runtime scalars).  ``kind`` is ``sum`` or ``max``.
    """

    name: str
    kind: str
    expr: str
    when: str
    mask: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("sum", "max"):
            raise ValueError(f"reduction {self.name!r}: kind must be 'sum' or 'max'")
        Expression(self.expr)
        if self.mask is not None:
            Expression(self.mask)


@dataclass(frozen=True)
class Slot:
    """A runtime-valued, time-windowed ``do(target := value)`` slot (value and window are data)."""

    target: str
    kind: str  # state | algebraic | parameter | input


@dataclass(frozen=True)
class Replacement:
    """A time-windowed replacement of ``target``'s mechanism by ``expr`` (structural)."""

    target: str
    expr: str


@dataclass(frozen=True)
class KernelSpec:
    """Everything that decides the generated source."""

    plant: Plant
    slots: tuple[Slot, ...] = ()
    replacements: tuple[Replacement, ...] = ()
    hold: frozenset[str] = frozenset()
    reductions: tuple[Reduction, ...] = ()
    symptom_params: tuple[str, ...] = ()
    #: generate the saturated variants of the step (tanh at +-1, exp at +0: speed only, the
    #: bits are the same; :mod:`counterfault.sim.saturation`)
    saturated_variant: bool = True
    #: faults whose magnitude is +0.0 in every world for the whole call: their terms are
    #: folded out of the generated step where that is exact (:func:`fold_lines`)
    absent: frozenset[str] = frozenset()

    @property
    def record_channels(self) -> tuple[str, ...]:
        """Per-world recorded channels; the exogenous inputs are shared and stored once."""
        p = self.plant
        return p.state_names + p.actuators + tuple(f"{s.name}_meas" for s in p.sensors)


def _cache_dir() -> Path:
    root = os.environ.get("COUNTERFAULT_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "counterfault"
    d = base / "kernels"
    d.mkdir(parents=True, exist_ok=True)
    return d


_LOADED: dict[str, ModuleType] = {}
_LLVM_READY = False


def _allow_runtime_alias_checks() -> None:
    """Let LLVM vectorise the world loop although it reads ~30 rows of ~10 arrays.

    Numba cannot mark array arguments ``noalias``, so the loop vectoriser must check at run
    time that the state rows it writes do not overlap the rows it reads; with the default
    thresholds (8 and 128 checks) it refuses ("too many memory checks needed") and the RK4
    body stays scalar.  The checks run once per loop entry (once per step and chunk), which
    is cheap against the loop body.  These are process-wide LLVM options; they only ever
    allow more loops to be vectorised and do not change any result's bits.
    """
    global _LLVM_READY
    if not _LLVM_READY:
        import llvmlite.binding as llvm

        llvm.set_option("", "-runtime-memory-check-threshold=100000")
        llvm.set_option("", "-vectorize-memory-check-threshold=100000")
        _LLVM_READY = True


def _structure_key(spec: KernelSpec) -> tuple:
    p = spec.plant
    mech = tuple((k, v.source) for k, v in p.mechanisms().items())
    return (
        KERNEL_FORMAT,
        p.name,
        p.parameter_names,
        p.input_names,
        p.fault_ids,
        tuple((lp.actuator, lp.sensor) for lp in p.loops),
        tuple(p.sensors),
        mech,
        spec.slots,
        spec.replacements,
        tuple(sorted(spec.hold)),
        spec.reductions,
        spec.symptom_params,
        spec.saturated_variant,
        tuple(sorted(spec.absent)),
    )


_BY_STRUCTURE: dict[tuple, ModuleType] = {}


@functools.cache
def _mathfn_digest() -> str:
    """Hash of the inlined math module's source: numba's cache of a kernel does not notice when
    a function it inlined changes, so the kernel's own source (its cache key) names it."""
    from counterfault.control import laws
    from counterfault.sim import mathfn

    text = Path(mathfn.__file__).read_bytes() + Path(laws.__file__).read_bytes()
    return hashlib.sha256(text).hexdigest()[:12]


def kernel(spec: KernelSpec) -> ModuleType:
    """The compiled kernel module for ``spec``: ``advance`` (chunks of worlds in parallel),
    ``_chunk`` (one chunk, no thread pool) and ``_chunk1`` (one world, scalar code).
    Generated, written, imported and cached; a second request for the same structure costs a
    dictionary lookup."""
    key = _structure_key(spec)
    if key in _BY_STRUCTURE:
        return _BY_STRUCTURE[key]
    # one generation at a time: the batches of a split coalition table ask from threads, and
    # CPython 3.11's ast.parse is not safe across threads (its AST state's recursion counter
    # is shared: "SystemError: AST constructor recursion depth mismatch", cpython gh-106905,
    # met once in the default suite)
    with _GENERATING:
        if key in _BY_STRUCTURE:
            return _BY_STRUCTURE[key]
        return _load(spec, key)


_GENERATING = threading.Lock()


def _load(spec: KernelSpec, key: tuple) -> ModuleType:
    src = generate_source(spec)
    digest = hashlib.sha256(src.encode()).hexdigest()[:16]
    if digest not in _LOADED:
        _allow_runtime_alias_checks()
        name = f"cfk_{digest}"
        path = _cache_dir() / f"{name}.py"
        if not path.exists() or path.read_text() != src:
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_text(src)
            os.replace(tmp, path)
        mspec = importlib.util.spec_from_file_location(name, path)
        assert mspec is not None and mspec.loader is not None
        mod = importlib.util.module_from_spec(mspec)
        sys.modules[name] = mod
        mspec.loader.exec_module(mod)
        _LOADED[digest] = mod
    _BY_STRUCTURE[key] = _LOADED[digest]
    return _LOADED[digest]


# ---------------------------------------------------------------------------------------------
class _Plan:
    """What the generator needs to know about the mechanisms of a spec."""

    def __init__(self, spec: KernelSpec) -> None:
        p = spec.plant
        self.spec = spec
        self.mech = p.mechanisms()
        self.rep = {r.target: (i, Expression(r.expr)) for i, r in enumerate(spec.replacements)}
        self.slot = {s.target: i for i, s in enumerate(spec.slots)}
        replaced = {t: e for t, (_, e) in self.rep.items()}
        self.order = p.algebraic_order(replaced)
        states = set(p.state_names)
        # An algebraic is state-dependent if (any version of) its mechanism reads a state or a
        # state-dependent algebraic; the others are constant over a step and are evaluated once.
        dep: set[str] = set()
        for a in self.order:
            reads = set(self.mech[a].names) | (
                set(self.rep[a][1].names) if a in self.rep else set()
            )
            if reads & (states | dep):
                dep.add(a)
        self.state_dependent = dep
        # held algebraics, and what they read, are evaluated once from the step-start state
        pro: set[str] = set()
        for a in reversed(self.order):
            if a in spec.hold or (a in pro):
                pro.add(a)
                reads = set(self.mech[a].names) | (
                    set(self.rep[a][1].names) if a in self.rep else set()
                )
                pro |= reads & set(self.order)
        self.prologue = [a for a in self.order if a not in dep or a in pro]
        self.in_stages = [a for a in self.order if a in dep and a not in spec.hold]
        # divisions by step-constant symbols become multiplications by a reciprocal computed
        # once per step (4 stages -> 1 division each)
        const = set(p.parameter_names) | set(p.fault_ids) | set(p.input_names)
        const |= {a for a in self.order if a not in dep}
        self.reciprocals = {n: f"inv_{n}" for n in const}
        self.used: set[str] = set()

    def _closure(self, var: str) -> list[str]:
        """``var`` and the algebraics it reads (through any version of their mechanisms),
        in evaluation order."""
        alg = set(self.order)
        need: set[str] = set()
        todo = [var]
        while todo:
            a = todo.pop()
            if a in need:
                continue
            need.add(a)
            reads = set(self.mech[a].names) | (
                set(self.rep[a][1].names) if a in self.rep else set()
            )
            todo += [n for n in reads if n in alg]
        return [a for a in self.order if a in need]

    def reads_actuator(self, signal: str) -> bool:
        """Whether a sensor of ``signal`` sees the controller's command of this tick: an
        actuator input, or an algebraic that reads one."""
        p = self.spec.plant
        if signal in p.actuators:
            return True
        if signal not in p.algebraic_names:
            return False
        act = set(p.actuators)
        for a in self._closure(signal):
            reads = set(self.mech[a].names) | (
                set(self.rep[a][1].names) if a in self.rep else set()
            )
            if reads & act:
                return True
        return False

    def sensed_algebraic(
        self,
        var: str,
        sidx: dict[str, int],
        pidx: dict[str, int],
        loop_of: dict[str, int],
    ) -> list[str]:
        """Lines (inside a loop over worlds ``w``) that compute algebraic ``var`` as
        ``ya_<var>`` from the state at the sampling instant: the parameters, faults, inputs,
        slots and replacements of the step, the algebraics it reads, its mechanism (names
        prefixed ``y_``, ``ya_``, ``yo_``, ``yr_``, so nothing of the RK4 body is touched;
        plain divisions)."""
        p = self.spec.plant
        chain = self._closure(var)
        reads: set[str] = set()
        for a in chain:
            reads |= set(self.mech[a].names)
            if a in self.rep:
                reads |= set(self.rep[a][1].names)
        names: dict[str, str] = {n: f"y_{n}" for n in reads}
        names.update({a: f"ya_{a}" for a in chain})
        fidx = {f: i for i, f in enumerate(p.fault_ids)}
        lines: list[str] = []
        for n in p.parameter_names:
            if n in reads:
                lines.append(f"y_{n} = P[{pidx[n]}, w]")
        for f in p.fault_ids:
            if f in reads:
                lines.append(f"y_{f} = FE[{fidx[f]}, w]")
        for n in p.input_names:
            if n in reads:
                lines.append(f"y_{n} = " + (f"U[{loop_of[n]}, w]" if n in loop_of else f"e_{n}"))
        for n in p.state_names:
            if n in reads:
                lines.append(f"y_{n} = X[{sidx[n]}, w]")  # state slots already applied
        for j, sl in enumerate(self.spec.slots):
            if sl.target in reads or sl.target in chain:
                lines.append(f"yo_{j} = t >= OT0[{j}, w] and t < OT1[{j}, w]")
                if sl.kind in ("parameter", "input"):
                    lines.append(f"y_{sl.target} = OV[{j}, w] if yo_{j} else y_{sl.target}")
        for a in chain:
            code = self.mech[a].rename(names, COMPILED, fma="fma")
            if a in self.rep:
                i, new = self.rep[a]
                k = len(self.spec.slots) + i
                lines.append(f"yr_{i} = t >= OT0[{k}, w] and t < OT1[{k}, w]")
                alt = new.rename(names, COMPILED, fma="fma")
                code = f"({alt}) if yr_{i} else ({code})"
            lines.append(f"ya_{a} = {code}")
            if a in self.slot:
                j = self.slot[a]
                lines.append(f"ya_{a} = OV[{j}, w] if yo_{j} else ya_{a}")
        return lines

    def names(self, stage: str) -> dict[str, str]:
        p = self.spec.plant
        m: dict[str, str] = {}
        m.update({n: f"p_{n}" for n in p.parameter_names})
        m.update({f: f"f_{f}" for f in p.fault_ids})
        m.update({n: f"u_{n}" for n in p.input_names})
        m.update({n: f"s{stage}_{n}" for n in p.state_names})
        m.update({n: f"a_{n}" for n in p.algebraic_names})
        return m

    def assign(
        self,
        target: str,
        var: str,
        stage: str,
        deriv: bool = False,
        functions: dict[str, str] = COMPILED,
    ) -> list[str]:
        names = self.names(stage)
        code = self.mech[var].rename(names, functions, self.reciprocals, self.used, fma="fma")
        if var in self.rep:
            i, new = self.rep[var]
            alt = new.rename(names, functions, self.reciprocals, self.used, fma="fma")
            code = f"({alt}) if r_{i} else ({code})"
        lines = [f"{target} = {code}"]
        if var in self.slot:
            j = self.slot[var]
            lines.append(
                f"{target} = 0.0 if o_{j} else {target}"
                if deriv
                else f"{target} = v_{j} if o_{j} else {target}"
            )
        return lines


def generate_source(spec: KernelSpec) -> str:
    """The Python source of the kernel module for ``spec`` (deterministic: it is the cache key)."""
    p = spec.plant
    plan = _Plan(spec)
    sidx = {n: i for i, n in enumerate(p.state_names)}
    pidx = {n: i for i, n in enumerate(p.parameter_names)}
    exo_inputs = list(p.exogenous_inputs)
    sensors = list(p.sensors)
    snames = [s.name for s in sensors]
    ns = len(sensors)
    ctrl_col = ns  # DIV[ns] = controller divisor, DIV[ns + 1] = recording divisor (0 = off)
    rec_col = ns + 1
    for r in spec.reductions:
        if r.when != "control" and r.when not in snames:
            raise ValueError(f"reduction {r.name!r}: unknown sampling event {r.when!r}")
    IND = "    "
    L: list[str] = []
    add = L.append

    # ---- the RK4 body (generated first: it decides which reciprocals are needed) ----------
    body: list[str] = []
    for n in p.state_names:
        body.append(f"s0_{n} = x_{n}")
    for a in plan.prologue:
        body += plan.assign(f"a_{a}", a, "0")

    def stages(functions: dict[str, str], out: str) -> list[str]:
        """The four RK4 stages and the update of ``out`` (the state array written)."""
        rk: list[str] = []
        steps = (("1", None), ("2", ("dt2", "k1")), ("3", ("dt2", "k2")), ("4", ("dt", "k3")))
        for st, prev in steps:
            for n in p.state_names:
                rk.append(
                    f"s{st}_{n} = x_{n}"
                    if prev is None
                    else f"s{st}_{n} = fma({prev[0]}, {prev[1]}_{n}, x_{n})"
                )
            for a in plan.in_stages:
                rk += plan.assign(f"a_{a}", a, st, functions=functions)
            for s_ in p.states:
                rk += plan.assign(f"k{st}_{s_.name}", s_.name, st, deriv=True, functions=functions)
            # the weighted sum k1 + 2 k2 + 2 k3 (+ k4 at the end) accumulates as the stages go,
            # so that 5 sums rather than 15 stage slopes stay live (fewer register spills)
            for n in p.state_names:
                if st == "1":
                    rk.append(f"ks_{n} = k1_{n}")
                elif st in ("2", "3"):
                    rk.append(f"ks_{n} = fma(2.0, k{st}_{n}, ks_{n})")
        for n in p.state_names:
            rk.append(f"{out}[{sidx[n]}, w] = fma(dt6, ks_{n} + k4_{n}, x_{n})")
        for j, sl in enumerate(spec.slots):
            if sl.kind == "state":
                r = sidx[sl.target]
                rk.append(f"{out}[{r}, w] = v_{j} if o_{j} else {out}[{r}, w]")
        return rk

    rk = stages(COMPILED, "X")
    # Saturated variants (sim.saturation): the step with tanh at +-1 and exp at +0 where every
    # world's argument is past its saturation (|x| >= 19.1, x < -708), which is where a
    # friction law tanh(omega / eps) and a Stribeck term exp(-(omega / omega_C)**2) spend most
    # of their time.  Tried most saturated first; a miss in any world of the chunk sends the
    # step to the next variant and finally the full body.  Same bits on every path.
    calls = {fn for fn in SATURABLE if any(f"{fn}(" in ln for ln in rk)}
    levels: list[frozenset[str]] = []
    if spec.saturated_variant and calls:
        levels.append(frozenset(calls))
        if calls == {"fexp", "ftanh"}:
            levels.append(frozenset({"ftanh"}))  # exp saturates far later than tanh
    rk_out = stages(COMPILED, "XN") if levels else []
    names0 = plan.names("0")
    used = sorted(plan.used, key=list(names0).index)
    # reciprocals of parameters without a windowed slot are constant for the whole call:
    # computed once per world before the time loop (RP), not at every step
    slotted = {sl.target for sl in spec.slots if sl.kind == "parameter"}
    const_params = [n for n in used if n in pidx and n not in slotted]
    recips = [f"inv_{n} = 1.0 / {names0[n]}" for n in used if n not in const_params]
    recips = [f"inv_{n} = RP[{const_params.index(n)}, w]" for n in const_params] + recips

    prologue: list[str] = []
    for n in p.parameter_names:
        prologue.append(f"p_{n} = P[{pidx[n]}, w]")
    # effective fault magnitudes: FE holds FM where the window is open at t, else 0.0; the
    # chunk rewrites it only at a step that reaches a window edge (see emit_chunk)
    for i, f in enumerate(p.fault_ids):
        prologue.append(f"f_{f} = FE[{i}, w]")
    for j, sl in enumerate(spec.slots):
        prologue.append(f"o_{j} = t >= OT0[{j}, w] and t < OT1[{j}, w]")
        prologue.append(f"v_{j} = OV[{j}, w]")
        if sl.kind == "parameter":
            prologue.append(f"p_{sl.target} = v_{j} if o_{j} else p_{sl.target}")
    for i, _ in enumerate(spec.replacements):
        k = len(spec.slots) + i
        prologue.append(f"r_{i} = t >= OT0[{k}, w] and t < OT1[{k}, w]")
    loop_of = {lp.actuator: li for li, lp in enumerate(p.loops)}
    for n in p.input_names:
        prologue.append(f"u_{n} = " + (f"U[{loop_of[n]}, w]" if n in loop_of else f"e_{n}"))
    for j, sl in enumerate(spec.slots):
        if sl.kind == "input":
            prologue.append(f"u_{sl.target} = v_{j} if o_{j} else u_{sl.target}")
    for n in p.state_names:
        prologue.append(f"x_{n} = X[{sidx[n]}, w]")
    for j, sl in enumerate(spec.slots):
        if sl.kind == "state":
            prologue.append(f"x_{sl.target} = v_{j} if o_{j} else x_{sl.target}")
    # reciprocals of parameters/faults/inputs first; those of step-constant algebraics after
    # the prologue algebraics (which `body` computes)
    alg_recips = [r for r in recips if r.split(" = ")[0][4:] in p.algebraic_names]
    base_recips = [r for r in recips if r not in alg_recips]
    world_body = prologue + base_recips + body + alg_recips + rk
    sat_body = prologue + base_recips + body + alg_recips + rk_out if levels else []
    single_body = prologue + base_recips + body + alg_recips + stages(SCALAR, "X")
    if spec.absent:
        # faults that are +0.0 everywhere in this call: their terms folded out where exact
        # (sim.fold; the engine normalises parameter rows so that none holds -0.0)
        def reciprocal_row(name: str) -> int | None:
            n = name[2:] if name.startswith("p_") else None
            if n is None or n not in pidx or n in slotted:
                return None
            if n not in const_params:
                const_params.append(n)
            return const_params.index(n)

        gates = {
            f"a_{a}"
            for a in p.algebraic_names
            if a not in plan.slot and a not in plan.rep and plan.mech[a].is_call("gate")
        }
        fold = functools.partial(
            fold_lines,
            zero={f"f_{f}" for f in spec.absent},
            nonneg=gates,
            notnegzero={f"p_{n}" for n in p.parameter_names if n not in slotted},
            reciprocal_row=reciprocal_row,
        )
        world_body = fold(world_body)
        sat_body = fold(sat_body) if sat_body else []
        single_body = fold(single_body)
    sat_bodies = [saturate_lines(sat_body, lv) for lv in levels]

    # ---- module header -----------------------------------------------------------------------
    add("# generated by counterfault.sim.codegen; do not edit")
    add(f"# plant: {p.name}; format {KERNEL_FORMAT}; mathfn {_mathfn_digest()}")
    add("import math")
    add("import numpy as np")
    add("from numba import njit, prange, uint64")
    extra = {"fma", "prefer_wide_vectors", "arrays_do_not_alias"}
    extra |= {name for pair in SATURABLE.values() for name in pair}
    imports = sorted(set(COMPILED.values()) | set(SCALAR.values()) | extra)
    add("from counterfault.sim.mathfn import " + ", ".join(imports))
    add("from counterfault.control.laws import open_loop_step, pi_step, pi_step_unclamped")
    add("")
    add("")
    args = (
        "X, P, FM, FT0, FT1, OV, OT0, OT1, grp, EXO, REF, OL, NZ, SENS, Y, U, CI,"
        " ACC, REC, SP, CP, DIV, k0, n, dt, rec_j0"
    )
    add('@njit(cache=True, parallel=True, nogil=True, error_model="numpy")')
    add(f"def advance({args}, edges):")
    add(f"{IND}for c in prange(edges.shape[0] - 1):")
    add(f"{IND * 2}_chunk({args}, edges[c], edges[c + 1])")
    add("")
    add("")

    def emit_chunk(fname: str, world_body: list[str], sat_bodies: list[list[str]]) -> None:
        """One chunk function: sensors, controller, reductions, recording, RK4."""
        add('@njit(cache=True, nogil=True, error_model="numpy")')
        add(f"def {fname}({args}, wa, wb):")
        add(f"{IND}arrays_do_not_alias()  # the caller passes distinct arrays (engine.simulate)")
        if vector_lanes() == 8 and fname == "_chunk":
            add(f"{IND}prefer_wide_vectors()  # 512-bit vectors in this function (AVX-512)")
        add(f"{IND}# unsigned world indices: numba then emits no negative-index wraparound, which")
        add(f"{IND}# would stop LLVM from vectorising the loops over worlds")
        add(f"{IND}uwa = uint64(wa)")
        add(f"{IND}uwb = uint64(wb)")
        add(f"{IND}RP = np.empty(({max(1, len(const_params))}, X.shape[1]))")
        if const_params:
            add(f"{IND}for w in range(uwa, uwb):")
            for i, n in enumerate(const_params):
                add(f"{IND * 2}RP[{i}, w] = 1.0 / P[{pidx[n]}, w]")
        nf = len(p.fault_ids)
        if nf:
            # FE[i, w] = FM[i, w] if FT0[i, w] <= t < FT1[i, w] else 0.0, the same expression
            # as before, evaluated only at steps where t reaches the next window edge of any
            # world (t_edge): t never decreases, so no test changes its value in between and
            # the step reads the bits it would have computed (1 load instead of 3 loads, 2
            # comparisons and a select per fault, world and step)
            add(f"{IND}FE = np.empty(({nf}, X.shape[1]))")
            add(f"{IND}t_edge = -math.inf")
        if sat_bodies:
            add(f"{IND}XN = np.empty_like(X)  # a saturated variant's new states")
        for i in range(len(sat_bodies)):
            add(f"{IND}skip{i} = 0  # steps before this one skip saturated variant {i}")
        add(f"{IND}Ts = DIV[{ctrl_col}] * dt")
        add(f"{IND}dt2 = 0.5 * dt")
        add(f"{IND}dt6 = dt / 6.0")
        # event phase counters (blocks start at multiples of every divisor, so phase 0 = sample)
        for e in range(ns + 2):
            add(f"{IND}c{e} = 0")
            add(f"{IND}j{e} = 0")
        add(f"{IND}for kk in range(n):")
        b = IND * 2
        bb = b + IND * 2
        add(f"{b}t = (k0 + kk) * dt")
        if nf:
            add(f"{b}if t >= t_edge:")
            add(f"{b}{IND}t_edge = math.inf")
            add(f"{b}{IND}for i in range({nf}):")
            add(f"{b}{IND * 2}for w in range(uwa, uwb):")
            add(f"{bb}{IND}lo = FT0[i, w]")
            add(f"{bb}{IND}hi = FT1[i, w]")
            add(f"{bb}{IND}FE[i, w] = FM[i, w] if (t >= lo and t < hi) else 0.0")
            add(f"{bb}{IND}t_edge = lo if (lo > t and lo < t_edge) else t_edge")
            add(f"{bb}{IND}t_edge = hi if (hi > t and hi < t_edge) else t_edge")
        add(f"{b}jc = j{ctrl_col} - 1 if c{ctrl_col} != 0 else j{ctrl_col}")
        for n in exo_inputs:
            add(f"{b}e_{n} = EXO[{exo_inputs.index(n)}, kk]")

        def sensor_block(si: int) -> None:
            s_ = sensors[si]
            pre_w: list[str] = []  # per world, before the sample: an algebraic's value
            if s_.signal in sidx:
                v = f"X[{sidx[s_.signal]}, w]"
            elif s_.signal in loop_of:
                v = f"U[{loop_of[s_.signal]}, w]"
            elif s_.signal in p.algebraic_names:
                pre_w = plan.sensed_algebraic(s_.signal, sidx, pidx, loop_of)
                v = f"ya_{s_.signal}"
            else:
                v = f"e_{s_.signal}"
            # The noise sample of world w is that of its group, NZ[grp[w], ...]: a gather,
            # which kept these loops (two of them at 10 kHz for the motor) from vectorising
            # well (4.5 of 27 ns per world-step, 256 worlds).  With one group the sample is
            # the same for every world, with two it is one of two: the product is taken once,
            # outside the loop, and the sum is the same double (same bits).
            one = f"SENS[{si}, 0] * NZ[0, {si}, j{si}]"
            two = f"SENS[{si}, 0] * NZ[1, {si}, j{si}]"
            variants = (
                ("NZ.shape[0] == 1", [f"nz0 = {one}"], "nz0"),
                (
                    "NZ.shape[0] == 2",
                    [f"nz0 = {one}", f"nz1 = {two}"],
                    "(nz1 if grp[w] != 0 else nz0)",
                ),
                ("", [], f"SENS[{si}, 0] * NZ[grp[w], {si}, j{si}]"),
            )
            add(f"{b}if c{si} == 0:")
            add(f"{b}{IND}q = SENS[{si}, 1]")
            add(f"{b}{IND}qo = SENS[{si}, 2]")
            for k, (cond, pre, noise) in enumerate(variants):
                add(f"{b}{IND}{'if' if k == 0 else 'elif'} {cond}:" if cond else f"{b}{IND}else:")
                c = b + IND * 2
                for line in pre:
                    add(f"{c}{line}")
                # the quantiser's switch is the same for every world: tested outside the loops
                add(f"{c}if q > 0.0:")
                add(f"{c}{IND}for w in range(uwa, uwb):")
                for line in pre_w:
                    add(f"{c}{IND * 2}{line}")
                add(f"{c}{IND * 2}v = qo + q * math.floor(({v} - qo) / q)")
                add(f"{c}{IND * 2}Y[{si}, w] = v + {noise}")
                add(f"{c}else:")
                add(f"{c}{IND}for w in range(uwa, uwb):")
                for line in pre_w:
                    add(f"{c}{IND * 2}{line}")
                add(f"{c}{IND * 2}Y[{si}, w] = {v} + {noise}")

        # do(x := c) on a state acts before anything reads the state in this step
        state_slots = [(j, sl) for j, sl in enumerate(spec.slots) if sl.kind == "state"]
        if state_slots:
            add(f"{b}for w in range(uwa, uwb):")
            for j, sl in state_slots:
                r = sidx[sl.target]
                add(f"{bb}if t >= OT0[{j}, w] and t < OT1[{j}, w]:")
                add(f"{bb}{IND}X[{r}, w] = OV[{j}, w]")

        # sensors of states (and of algebraics that read no actuator), then the controller,
        # then the sensors of inputs and of algebraics that read an actuator (they see the new
        # command, as the step does)
        early = [si for si, s_ in enumerate(sensors) if not plan.reads_actuator(s_.signal)]
        for si in early:
            sensor_block(si)
        # the controllers, one per loop: the law is a named compiled function (control.laws)
        # fed from the loop's row of the gain table CP (LoopGains.FIELDS)
        g = {f: LoopGains.index(f) for f in LoopGains.FIELDS}
        cis = [snames.index(lp.sensor) for lp in p.loops]
        add(f"{b}if c{ctrl_col} == 0:")
        add(f"{b}{IND}jc = j{ctrl_col}")
        for li, si_ in enumerate(cis):
            row = f"CP[{li}, "
            add(f"{b}{IND}umin = {row}{g['u_min']}]")
            add(f"{b}{IND}umax = {row}{g['u_max']}]")
            add(f"{b}{IND}if {row}{g['closed']}] > 0.5:")
            add(f"{b}{IND * 2}kp = {row}{g['kp']}]")
            add(f"{b}{IND * 2}ki_ts = {row}{g['ki']}] * Ts")
            add(f"{b}{IND * 2}k_acc = {row}{g['k_acc']}]")
            add(f"{b}{IND * 2}k_vel = {row}{g['k_vel']}]")
            add(f"{b}{IND * 2}r = REF[{li}, 0, jc]")
            add(f"{b}{IND * 2}r_vel = REF[{li}, 1, jc]")
            add(f"{b}{IND * 2}r_acc = REF[{li}, 2, jc]")
            # a bumpless start (the run's first tick; CP holds the flag for the first block
            # only): the integrator that makes this tick's command the loop's u0
            add(f"{b}{IND * 2}if kk == 0 and {row}{g['bumpless']}] > 0.5:")
            add(f"{b}{IND * 3}u_0 = {row}{g['u0']}]")
            add(f"{b}{IND * 3}for w in range(uwa, uwb):")
            add(
                f"{bb}{IND * 2}CI[{li}, w] = u_0 - (kp * (r - Y[{si_}, w]) + k_acc * r_acc"
                " + k_vel * r_vel)"
            )
            # clamping anti-windup (pi_step), or none (pi_step_unclamped): one loop each
            for k, law in enumerate(("pi_step", "pi_step_unclamped")):
                cond = f"{row}{g['clamp']}] > 0.5" if k == 0 else ""
                add(f"{b}{IND * 2}if {cond}:" if cond else f"{b}{IND * 2}else:")
                add(f"{b}{IND * 3}for w in range(uwa, uwb):")
                add(
                    f"{bb}{IND * 2}U[{li}, w], CI[{li}, w] = {law}(r - Y[{si_}, w], CI[{li}, w],"
                    " r_acc, r_vel, kp, ki_ts, k_acc, k_vel, umin, umax)"
                )
            add(f"{b}{IND}else:")
            add(f"{b}{IND * 2}for w in range(uwa, uwb):")
            add(f"{bb}{IND}U[{li}, w] = open_loop_step(OL[{li}, jc], umin, umax)")
        for si in range(ns):
            if si not in early:
                sensor_block(si)

        # streamed reductions, grouped by sampling event
        rnames = {n: f"X[{i}, w]" for n, i in sidx.items()}
        rnames.update({f"{s_.name}_meas": f"Y[{i}, w]" for i, s_ in enumerate(sensors)})
        rnames.update({n: f"SP[{i}]" for i, n in enumerate(spec.symptom_params)})
        # the first loop's reference, error and command as ref, err, u_cmd; every loop's as
        # ref_<sensor>, err_<sensor>, u_cmd_<actuator>
        for li, (lp, si_) in enumerate(zip(p.loops, cis, strict=True)):
            names = [(f"ref_{lp.sensor}", f"err_{lp.sensor}", f"u_cmd_{lp.actuator}")]
            if li == 0:
                names.append(("ref", "err", "u_cmd"))
            for ref_n, err_n, cmd_n in names:
                rnames[ref_n] = f"REF[{li}, 0, jc]"
                rnames[err_n] = f"(REF[{li}, 0, jc] - Y[{si_}, w])"
                rnames[cmd_n] = f"U[{li}, w]"
        events: dict[str, list[int]] = {}
        for ri, r in enumerate(spec.reductions):
            events.setdefault(r.when, []).append(ri)
        for when, idxs in events.items():
            col = ctrl_col if when == "control" else snames.index(when)
            add(f"{b}if c{col} == 0:")
            add(f"{b}{IND}for w in range(uwa, uwb):")
            texts: list[str] = []
            for ri in idxs:
                r = spec.reductions[ri]
                try:
                    texts.append(Expression(r.expr).rename(rnames, COMPILED))
                    texts.append(Expression(r.mask).rename(rnames, COMPILED) if r.mask else "")
                except KeyError as exc:
                    raise ValueError(f"reduction {r.name!r} reads unknown name {exc}") from None
            # a call or a value that several reductions of this event read (a sector gate,
            # a squared current) is computed once per world: the same bits, a fraction of
            # the work at 10 kHz
            temps, texts = _shared_subexpressions(texts, f"rs{col}")  # names unique per event
            for name, text in temps:
                add(f"{bb}{name} = {text}")
            for k, ri in enumerate(idxs):
                r = spec.reductions[ri]
                ex, mk = texts[2 * k], texts[2 * k + 1] or None
                # branch-free (a masked-out sample adds 0 / keeps the maximum), so the loop
                # over worlds vectorises
                if r.kind == "sum":
                    add(
                        f"{bb}ACC[{ri}, w] += ({ex} if {mk} else 0.0)"
                        if mk
                        else f"{bb}ACC[{ri}, w] += {ex}"
                    )
                else:
                    # `&`, not `and`: a short-circuit `and` is a branch inside the loop, which
                    # kept the whole loop over worlds scalar (a masked maximum of |i| at 10 kHz
                    # cost 9 of 45 ns per world-step); `&` of two booleans selects the same
                    add(f"{bb}rv = {ex}")
                    cond = f"(({mk}) != 0) & (rv > ACC[{ri}, w])" if mk else f"rv > ACC[{ri}, w]"
                    add(f"{bb}ACC[{ri}, w] = rv if {cond} else ACC[{ri}, w]")

        # decimated recording
        add(f"{b}if DIV[{rec_col}] > 0 and c{rec_col} == 0:")
        add(f"{b}{IND}jr = rec_j0 + j{rec_col}")
        # the recorded worlds are the first REC.shape[0] (engine.simulate: record_worlds)
        add(f"{b}{IND}for w in range(uwa, min(uwb, uint64(REC.shape[0]))):")
        col = 0
        for n in p.state_names:
            add(f"{bb}REC[w, {col}, jr] = X[{sidx[n]}, w]")
            col += 1
        for li in range(len(p.loops)):
            add(f"{bb}REC[w, {col}, jr] = U[{li}, w]")
            col += 1
        for si in range(ns):
            add(f"{bb}REC[w, {col}, jr] = Y[{si}, w]")
            col += 1

        # advance the event counters
        for e in range(ns + 2):
            add(f"{b}if c{e} == 0:")
            add(f"{b}{IND}j{e} += 1")
            add(f"{b}c{e} += 1")
            add(f"{b}if c{e} >= DIV[{e}]:")
            add(f"{b}{IND}c{e} = 0")

        # the RK4 step, worlds innermost (the vectorised loop)
        full = b
        if sat_bodies:
            # the saturated variants first; after a miss, variant i is skipped for SAT_BACKOFF
            # steps; the full body where none stepped
            add(f"{b}stepped = False")
            for i, sb in enumerate(sat_bodies):
                add(f"{b}if {'' if i == 0 else 'not stepped and '}kk >= skip{i}:")
                add(f"{b}{IND}bad = 0")
                add(f"{b}{IND}for w in range(uwa, uwb):")
                for line in sb:
                    add(b + IND * 2 + line)
                add(f"{b}{IND}if bad:")
                add(f"{b}{IND * 2}skip{i} = kk + {SAT_BACKOFF}")
                add(f"{b}{IND}else:")
                add(f"{b}{IND * 2}stepped = True")
                add(f"{b}{IND * 2}for w in range(uwa, uwb):")
                for k in range(len(sidx)):
                    add(f"{b}{IND * 3}X[{k}, w] = XN[{k}, w]")
            add(f"{b}if not stepped:")
            full = b + IND
        add(f"{full}for w in range(uwa, uwb):")
        for line in world_body:
            add(full + IND + line)

    emit_chunk("_chunk", world_body, sat_bodies)
    # One world runs the scalar code of the loop anyway; its own function uses exp and tanh
    # with early returns (mathfn.fexp_b/ftanh_b, the same bits), which a scalar step can take
    # and a vector cannot.  Compiled only when a one-world run first calls it.
    add("")
    add("")
    emit_chunk("_chunk1", single_body, [])
    return "\n".join(L) + "\n"


#: compiled math functions that cost about an instruction (not counted by fold_savings)
_CHEAP_CALLS = frozenset({"fma", "fabs", "fmin", "fmax"})


def fold_savings(spec: KernelSpec, faults: Sequence[str]) -> dict[str, int]:
    """For each fault, how much folding it out of the step (``spec.absent``) removes from the
    vector kernel: the calls of compiled math functions (an angular gate, exp, tanh, ...)
    and the divisions that leave its generated source, counted in the plain step (the
    saturated variants repeat it; without them a source is generated in half the time).  A
    measure of work, not of time: for the motor, FEF3 and FMF4 each take out an angular
    gate at every RK4 stage (4 calls; folding either saves ~11 % of a world-step,
    docs/performance.md), the other faults nothing."""
    import re

    from counterfault.sim import mathfn

    call = re.compile(r"\b([A-Za-z_]\w*)\(")

    def cost(s: KernelSpec) -> int:
        src = generate_source(s)
        body = src[src.index("def _chunk(") : src.index("def _chunk1(")]
        calls = sum(
            1
            for m in call.finditer(body)
            if m.group(1) not in _CHEAP_CALLS and hasattr(mathfn, m.group(1))
        )
        return calls + body.count(" / ")

    plain = replace(spec, saturated_variant=False)
    base = cost(plain)
    return {f: base - cost(replace(plain, absent=plain.absent | {f})) for f in faults}


def _shared_subexpressions(
    texts: list[str], prefix: str
) -> tuple[list[tuple[str, str]], list[str]]:
    """Temporaries for the calls, and the whole expressions, that occur more than once in
    ``texts`` (straight-line, side-effect-free code): ``(temporaries, texts rewritten)``, the
    temporaries in an order that computes each before its first reader.  Empty texts stay."""
    trees = [ast.parse(t, mode="eval").body if t else None for t in texts]
    count: dict[str, int] = {}
    for tree in trees:
        if tree is not None:
            for node in ast.walk(tree):  # the whole expression, and every call in it
                if node is tree or isinstance(node, ast.Call):
                    key = ast.unparse(node)
                    count[key] = count.get(key, 0) + 1
    shared = {t for t, n in count.items() if n > 1 and not _is_atom(t)}
    names: dict[str, str] = {}
    temps: list[tuple[str, str]] = []

    class _Sub(ast.NodeTransformer):
        def visit(self, node: ast.AST) -> ast.AST:
            key = ast.unparse(node) if isinstance(node, ast.expr) else None
            node = super().visit(node)  # children first: a temporary reads earlier ones
            if key in shared:
                if key not in names:
                    names[key] = f"{prefix}_{len(names)}"
                    temps.append((names[key], ast.unparse(node)))
                return ast.Name(id=names[key], ctx=ast.Load())
            return node

    out = [ast.unparse(_Sub().visit(tree)) if tree is not None else "" for tree in trees]
    return temps, out


def _is_atom(text: str) -> bool:
    """A name, a constant or an array element: nothing to save by a temporary."""
    node = ast.parse(text, mode="eval").body
    return isinstance(node, (ast.Name, ast.Constant, ast.Subscript))


# ---------------------------------------------------------------------------------------------
def reference_rhs(spec: KernelSpec) -> Callable[..., list[float]]:
    """A plain-Python right-hand side with libm functions, for the independent solver.

    ``rhs(x, p, f, u)`` takes the state vector and dicts of parameters, effective fault
    magnitudes and inputs, and returns the derivatives in state order.  Slots and
    replacements are not supported here.  Built once per plant structure.
    """
    key = _structure_key(KernelSpec(spec.plant))
    if key not in _RHS:
        _RHS[key] = _build_reference_rhs(spec.plant)
    return _RHS[key]


_RHS: dict[tuple, Callable[..., list[float]]] = {}


def _build_reference_rhs(p: Plant) -> Callable[..., list[float]]:
    names = {n: n for n in p.parameter_names + p.fault_ids + p.input_names + p.state_names}
    names.update({n: n for n in p.algebraic_names})
    fn = {k: f"_F_{k}" for k in REFERENCE}
    body = []
    for n in p.parameter_names:
        body.append(f"{n} = _p[{n!r}]")
    for n in p.fault_ids:
        body.append(f"{n} = _f.get({n!r}, 0.0)")
    for n in p.input_names:
        body.append(f"{n} = _u[{n!r}]")
    for i, n in enumerate(p.state_names):
        body.append(f"{n} = _x[{i}]")
    mech = p.mechanisms()
    for a in p.algebraic_order():
        body.append(f"{a} = {mech[a].rename(names, fn)}")
    body.append("return [" + ", ".join(s.derivative.rename(names, fn) for s in p.states) + "]")
    src = "def rhs(_x, _p, _f, _u):\n" + textwrap.indent("\n".join(body), "    ") + "\n"
    ns: dict[str, object] = {f"_F_{k}": v for k, v in REFERENCE.items()}
    exec(compile(src, f"<reference rhs {p.name}>", "exec"), ns)
    return ns["rhs"]  # type: ignore[return-value]
