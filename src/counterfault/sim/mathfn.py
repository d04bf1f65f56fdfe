"""Branch-free elementary functions that LLVM can vectorise, and the kernel's intrinsics.

The installed llvmlite ships no vector math library, so a loop that calls ``math.exp`` or
``math.tanh`` is not vectorised.  These versions use only +, *, fused multiply-add, /,
comparisons and selects: ``exp`` by Cody-Waite range reduction x = n·ln2 + r (|r| <= ln2/2),
a degree-13 Taylor polynomial for e^r (truncation < 4e-18, Estrin's scheme) and 2^n exactly
(:func:`pow2`: a table or its bits, by CPU).  They are accurate to a few ulp (checked against
libm in tests/test_mathfn.py).

Fused multiply-adds are written out as :func:`fma` (LLVM's ``llvm.fma`` intrinsic: one
rounding, in scalar and vector code alike) instead of being left to ``fastmath``: a contraction
the compiler chooses may differ between the vectorised loop and its scalar remainder, and then a
world's bits would depend on its SIMD lane.  An explicit ``fma`` is the same operation in every
lane and on every machine (where the CPU has no FMA unit LLVM calls libm's exact ``fma``).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types, uint64
from numba.extending import intrinsic

from counterfault.scm.expr import LIBM

_LN2_HI = 6.93147180369123816490e-01  # ln 2, high part (exact n*_LN2_HI for |n| < 2^20)
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_TWO_PI = 2.0 * math.pi
#: 1.5 * 2^52: (x + _SHIFT) - _SHIFT is x rounded to the nearest integer (|x| < 2^51), in two
#: additions instead of floor() and two integer conversions on the critical path.
_SHIFT = 6755399441055744.0
_INV_TWO_PI = 1.0 / _TWO_PI


@intrinsic
def fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """a*b + c with a single rounding (``llvm.fma.f64``); vectorises like any arithmetic."""
    if not all(isinstance(t, (types.Float, types.Integer)) for t in (a, b, c)):
        return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        pairs = zip(args, signature.args, strict=True)
        vals = [context.cast(builder, v, t, types.float64) for v, t in pairs]
        return builder.call(fn, vals)

    return sig, codegen


@intrinsic
def pow2n(typingctx, n):  # type: ignore[no-untyped-def]
    """2**n for an integer-valued float ``n`` in [-1022, 1023], built from its bits.

    ``n + 1.5 * 2**52`` holds n in the low bits of its mantissa (the addition is exact), so
    ``(bits + 1023) << 52`` is the bit pattern of 2**n: three integer operations and two
    bit casts that every x86-64 vector unit has (AVX2 included).  A table lookup needs a
    gather, which LLVM's cost model for CPUs with slow gathers (AMD Zen) refuses to vectorise,
    and then the whole loop over worlds stays scalar.  Exact, like the table (:func:`pow2`
    reads the table where the CPU has AVX-512).
    """
    if not isinstance(n, types.Float):
        return None
    sig = types.float64(types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        d, i64 = ir.DoubleType(), ir.IntType(64)
        t = builder.fadd(args[0], ir.Constant(d, _SHIFT))
        b = builder.bitcast(t, i64)
        k = builder.add(b, ir.Constant(i64, 1023))
        return builder.bitcast(builder.shl(k, ir.Constant(i64, 52)), d)

    return sig, codegen


@intrinsic
def prefer_wide_vectors(typingctx):  # type: ignore[no-untyped-def]
    """Let LLVM use 512-bit vectors in the function that calls this (a no-op without AVX-512).

    LLVM tunes recent Intel CPUs to prefer 256-bit vectors (``prefer-256-bit``) for fear of
    frequency drops; numba offers only a process-wide switch (``NUMBA_CPU_FEATURES``).  The
    function attribute ``"prefer-vector-width"="512"`` is LLVM's per-function override, so only
    the kernel changes.  The vector width changes no result: there is no fastmath, every lane
    computes the same IEEE operations.
    """
    sig = types.none()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        # llvmlite's FunctionAttributes only admits its list of keyword attributes; a string
        # attribute is written out verbatim, so it is added to the underlying set directly.
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def arrays_do_not_alias(typingctx):  # type: ignore[no-untyped-def]
    """Mark the data pointer of every array argument of the calling function ``noalias``.

    Numba cannot say that two array arguments never overlap, so before each vectorised loop
    LLVM emits run-time overlap checks between every array row it writes and every row it
    reads: about a thousand instructions on each entry of the motor's RK4 loop, i.e. at every
    step of every chunk of worlds.  The kernel's caller (``engine.simulate``) passes distinct
    arrays and checks that the ones the kernel writes share memory with no other argument, so
    the promise holds and the checks go.  Numba passes an array as its struct's fields; the
    data pointer is field 4 (meminfo, parent, nitems, itemsize, data, shape, strides), which is
    what the argument names say.  Where they do not (another numba), nothing is marked and
    the checks simply stay.
    """
    sig = types.none()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        for a in builder.function.args:
            if (
                isinstance(a.type, ir.PointerType)
                and a.name.startswith("arg.")
                and a.name.endswith(".4")
            ):
                a.add_attribute("noalias")
        return context.get_dummy_value()

    return sig, codegen


def host_has_avx512() -> bool:
    """Whether this CPU has AVX-512F (the kernel then uses 8-wide vectors of doubles)."""
    import llvmlite.binding as llvm

    return "+avx512f" in llvm.get_host_cpu_features().flatten().split(",")


#: 2**k for k = -1022..1023, indexed by k + 1022: the AVX-512 path of :func:`pow2`
_POW2 = np.array([2.0 ** (k - 1022) for k in range(2046)])
#: whether :func:`pow2` reads the table (a compile-time constant of the kernel)
_GATHER = host_has_avx512()


@njit(cache=True, error_model="numpy", inline="always")
def pow2(n: float) -> float:
    """2**n for an integer-valued ``n`` in [-1022, 1023], exact on every path.

    Where the CPU has AVX-512 a table gather (measured faster there than assembling the bits,
    docs/performance.md); elsewhere :func:`pow2n`: on an AVX2 CPU (AMD EPYC, Zen 3) LLVM's cost
    model does not vectorise a loop with a gather, and the motor's RK4 loop over worlds stayed
    scalar (600 worlds on 2 threads: 67.7 ns per world-step with the table, 25.5 with the
    bits).  Both give the same numbers, so a result's bits do not depend on the path.
    """
    if _GATHER:
        return _POW2[uint64(n + 1022.0)]
    return pow2n(n)


@njit(cache=True, error_model="numpy", inline="always")
def _poly_reduced(r: float) -> float:
    """P(r) with e^r = 1 + r P(r) for |r| <= ln2/2: Taylor to degree 13 (truncation < 4e-18).

    Estrin's scheme: the same accuracy with a dependency chain of four multiply-adds instead of
    thirteen (a single world's step is latency-bound: this sits on its critical path).
    """
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    # coefficients c_k = 1/(k+1)!, k = 0..12, grouped in pairs
    a01 = fma(r, 0.5, 1.0)
    a23 = fma(r, 1.0 / 24.0, 1.0 / 6.0)
    a45 = fma(r, 1.0 / 720.0, 1.0 / 120.0)
    a67 = fma(r, 1.0 / 40320.0, 1.0 / 5040.0)
    a89 = fma(r, 1.0 / 3628800.0, 1.0 / 362880.0)
    a1011 = fma(r, 1.0 / 479001600.0, 1.0 / 39916800.0)
    a12 = 1.0 / 6227020800.0
    b0 = fma(r2, a23, a01)
    b1 = fma(r2, a67, a45)
    b2 = fma(r2, a1011, a89)
    c0 = fma(r4, b1, b0)
    c1 = fma(r4, a12, b2)
    return fma(r8, c1, c0)


@njit(cache=True, error_model="numpy", inline="always")
def fexp(x: float) -> float:
    """e^x; results below 2^-1022 (x < -708) flush to 0, +inf above 709.78, NaN stays NaN."""
    n = fma(x, _INV_LN2, _SHIFT) - _SHIFT
    # n >= -1021 keeps every intermediate normal where x < -708 (the result is 0 there anyway):
    # a subnormal 2^n r would cost a microcode assist of ~100 cycles per operation
    n = n if n > -1021.0 else -1021.0
    r = fma(-n, _LN2_LO, fma(-n, _LN2_HI, x))
    s = pow2(n if n < 1023.0 else 1023.0)  # n >= -1021 already
    y = fma(s * r, _poly_reduced(r), s)  # 2^n (1 + r P(r)); scaling by 2^n is exact
    y = y + y if n > 1023.0 else y  # 709.44 < x <= 709.78: 2^1024 is not in the table
    # the special cases are known from x long before y: one select at the end of the chain
    special = 0.0 if x < -708.0 else (math.inf if x > 709.78 else x)
    return special if (x < -708.0 or x > 709.78 or x != x) else y


@njit(cache=True, error_model="numpy", inline="always")
def ftanh(x: float) -> float:
    """tanh(x) = -expm1(-2|x|) / (2 + expm1(-2|x|)), with the sign of x; exact ±1 past 19.1."""
    a = min(abs(x), 20.0)
    y = a + a
    n = fma(a, 2.0 * _INV_LN2, _SHIFT) - _SHIFT  # round(2a / ln2), 0 <= n <= 58
    r = fma(-n, _LN2_LO, fma(-n, _LN2_HI, y))
    m = -n if -n > -58.0 else -58.0  # NaN -> -58
    s = pow2(m if m < 0.0 else 0.0)  # 2^{-n}, exact
    # e^{-y} - 1 = 2^{-n} (e^{-r} - 1) + (2^{-n} - 1), with e^{-r} - 1 = -r P(-r)
    em1 = fma(s * -r, _poly_reduced(-r), s - 1.0)
    t = abs(em1 / (2.0 + em1))  # em1 <= 0: this is -em1 / (2 + em1), and +0 at 0
    t = 1.0 if a >= 19.1 else t
    t = math.copysign(t, x)
    return x if x != x else t


@njit(cache=True, error_model="numpy", inline="always")
def fexp_b(x: float) -> float:
    """``fexp(x)``, bit for bit, with early returns for a scalar step.

    For |x| < 0.34 the reduction gives n = 0, r = x and 2^n = 1 exactly, so e^x is
    1 + x P(x) straight away (a shorter critical path); below -708 the result is 0.  A vector
    loop computes both sides of a branch, which is why the vectorised kernel uses ``fexp``.
    """
    if abs(x) < 0.34:  # |x| / ln2 < 0.4905: the rounding gives n = 0
        return fma(x, _poly_reduced(x), 1.0)
    if x < -708.0:
        return 0.0
    return fexp(x)


@njit(cache=True, error_model="numpy", inline="always")
def ftanh_b(x: float) -> float:
    """``ftanh(x)``, bit for bit, returning +-1 at once where it saturates (scalar steps)."""
    if abs(x) >= 19.1:
        return math.copysign(1.0, x)
    return ftanh(x)


@njit(cache=True, error_model="numpy", inline="always")
def ftanh_sat(x: float) -> float:
    """``ftanh(x)`` where it saturates: exactly +-1 for |x| >= 19.1 (:func:`ftanh_miss` is
    False there).  The kernel's saturated variants call it (:mod:`counterfault.sim.saturation`)."""
    return math.copysign(1.0, x)


@njit(cache=True, error_model="numpy", inline="always")
def ftanh_miss(x: float) -> bool:
    """Whether ``ftanh_sat(x)`` is not ``ftanh(x)``: |x| < 19.1, or NaN."""
    return not (abs(x) >= 19.1)


@njit(cache=True, error_model="numpy", inline="always")
def fexp_sat(x: float) -> float:
    """``fexp(x)`` where it flushes to 0: exactly +0 for x < -708 (:func:`fexp_miss` is False)."""
    return 0.0


@njit(cache=True, error_model="numpy", inline="always")
def fexp_miss(x: float) -> bool:
    """Whether ``fexp_sat(x)`` is not ``fexp(x)``: x >= -708, or NaN."""
    return not (x < -708.0)


@njit(cache=True, error_model="numpy")
def fsign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def fwrap_pi(x: float) -> float:
    """x wrapped into [-pi, pi) (up to rounding at the ends); a multiplication by 1/(2 pi),
    not a division: it runs twice per RK4 stage in the motor (two gates)."""
    return x - _TWO_PI * np.floor((x + math.pi) * _INV_TWO_PI)


@njit(cache=True, error_model="numpy", inline="always")
def fgate(theta: float, theta0: float, delta: float) -> float:
    """Angular gate of eq. 9: 1 if |wrap_pi(theta - theta0)| <= delta, else 0."""
    return 1.0 if abs(fwrap_pi(theta - theta0)) <= delta else 0.0


@njit(cache=True, error_model="numpy")
def fsqrt(x: float) -> float:
    return math.sqrt(x)


@njit(cache=True, error_model="numpy")
def fabs(x: float) -> float:
    return abs(x)


@njit(cache=True, error_model="numpy")
def fmin(a: float, b: float) -> float:
    return a if a < b else b


@njit(cache=True, error_model="numpy")
def fmax(a: float, b: float) -> float:
    return a if a > b else b


#: Expression function name -> (compiled name in this module, plain-Python reference version).
COMPILED = {
    "exp": "fexp",
    "tanh": "ftanh",
    "abs": "fabs",
    "sign": "fsign",
    "sqrt": "fsqrt",
    "wrap_pi": "fwrap_pi",
    "gate": "fgate",
    "min": "fmin",
    "max": "fmax",
}


#: libm-based versions, used by the independent reference solver (scipy) and the dt check.
REFERENCE = LIBM
