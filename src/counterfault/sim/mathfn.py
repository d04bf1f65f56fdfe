"""Branch-free elementary functions that LLVM can vectorise.

The installed llvmlite ships no vector math library, so a loop that calls ``math.exp`` or
``math.tanh`` is not vectorised.  These versions use only +, *, /, comparisons and selects:
``exp`` by Cody-Waite range reduction x = n·ln2 + r (|r| <= ln2/2), a degree-13 Taylor
polynomial for e^r (truncation < 4e-18, Estrin's scheme) and 2^n from a table of exact
powers of two.  They are
accurate to a few ulp (checked against libm in tests/test_mathfn.py) and, being plain IEEE
arithmetic without fastmath, give the same bits in every SIMD lane.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_LN2_HI = 6.93147180369123816490e-01  # ln 2, high part (exact n*_LN2_HI for |n| < 2^20)
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00


#: 2**k for k = -1022..1023, indexed by k + 1022.  A table gather vectorises (AVX2/AVX-512
#: gathers) and costs less than assembling 2**n from its bits; numba embeds it as a constant.
_POW2 = np.array([2.0 ** (k - 1022) for k in range(2046)])


@njit(cache=True, error_model="numpy", inline="always")
def _expm1_reduced(r: float) -> float:
    """e^r - 1 for |r| <= ln2/2: Taylor to degree 13 (truncation < 4e-18), Estrin's scheme.

    Estrin rather than Horner: the same accuracy with a dependency chain of depth ~5 instead
    of 13 multiply-adds (without fastmath LLVM does not fuse them, so Horner's chain is long).
    """
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    # coefficients c_k = 1/k!, k = 1..13, grouped in pairs
    a01 = 1.0 + r * 0.5
    a23 = 1.0 / 6.0 + r * (1.0 / 24.0)
    a45 = 1.0 / 120.0 + r * (1.0 / 720.0)
    a67 = 1.0 / 5040.0 + r * (1.0 / 40320.0)
    a89 = 1.0 / 362880.0 + r * (1.0 / 3628800.0)
    a1011 = 1.0 / 39916800.0 + r * (1.0 / 479001600.0)
    a12 = 1.0 / 6227020800.0
    b0 = a01 + r2 * a23
    b1 = a45 + r2 * a67
    b2 = a89 + r2 * a1011
    c0 = b0 + r4 * b1
    c1 = b2 + r4 * a12
    return r * (c0 + r8 * c1)


@njit(cache=True, error_model="numpy", inline="always")
def fexp(x: float) -> float:
    """e^x; results below 2^-1022 (x < -708) flush to 0, +inf above 709.78, NaN stays NaN."""
    xc = min(max(x, -708.0), 709.0)
    xc = 0.0 if x != x else xc  # NaN must not reach the table index (it would read anywhere)
    n = math.floor(xc * _INV_LN2 + 0.5)
    r = (xc - n * _LN2_HI) - n * _LN2_LO
    y = (_expm1_reduced(r) + 1.0) * _POW2[uint64(n + 1022.0)]  # unsigned: no wraparound
    y = 0.0 if x < -708.0 else y
    y = math.inf if x > 709.78 else y
    return x if x != x else y


@njit(cache=True, error_model="numpy", inline="always")
def ftanh(x: float) -> float:
    """tanh(x) = -expm1(-2|x|) / (2 + expm1(-2|x|)), with the sign of x; exact ±1 past 19.1."""
    a = min(abs(x), 20.0)
    a = 0.0 if x != x else a  # NaN must not reach the table index
    y = 2.0 * a
    n = math.floor(y * _INV_LN2 + 0.5)
    r = (y - n * _LN2_HI) - n * _LN2_LO
    q = _expm1_reduced(-r)  # e^{-r} - 1
    s = _POW2[uint64(1022.0 - n)]  # 2^{-n}, exact (0 <= n <= 58 here)
    em1 = s * q + (s - 1.0)  # e^{-y} - 1 = 2^{-n} (e^{-r} - 1) + (2^{-n} - 1)
    t = -em1 / (2.0 + em1)
    t = 1.0 if a >= 19.1 else t
    t = t if x >= 0 else -t
    return x if x != x else t


@njit(cache=True, error_model="numpy")
def fsign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True, error_model="numpy")
def fwrap_pi(x: float) -> float:
    """x wrapped into [-pi, pi)."""
    return x - 2.0 * math.pi * math.floor((x + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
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


def _py_wrap_pi(x: float) -> float:
    return x - 2.0 * math.pi * math.floor((x + math.pi) / (2.0 * math.pi))


#: libm-based versions, used by the independent reference solver (scipy) and the dt check.
REFERENCE = {
    "exp": math.exp,
    "tanh": math.tanh,
    "abs": abs,
    "sign": lambda x: 1.0 if x > 0 else (-1.0 if x < 0 else 0.0),
    "sqrt": math.sqrt,
    "wrap_pi": _py_wrap_pi,
    "gate": lambda th, th0, d: 1.0 if abs(_py_wrap_pi(th - th0)) <= d else 0.0,
    "min": min,
    "max": max,
}
