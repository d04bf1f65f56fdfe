"""The vectorisable exp/tanh against libm: a few ulp (they replace libm inside the kernel)."""

import math

import numpy as np
from numba import njit

from counterfault.sim.mathfn import fexp, ftanh

ULP = np.finfo(float).eps


def test_exp_matches_libm_within_two_ulp_over_its_range():
    xs = np.concatenate([np.linspace(-708, 709, 20001), np.linspace(-1e-3, 1e-3, 201)])
    worst = max(abs(fexp(x) - math.exp(x)) / math.exp(x) for x in xs)
    assert worst <= 2 * ULP


def test_exp_special_values():
    assert fexp(0.0) == 1.0
    assert fexp(-800.0) == 0.0
    assert math.isinf(fexp(800.0))
    assert math.isnan(fexp(math.nan))


def test_tanh_matches_libm_within_four_ulp_and_saturates_exactly():
    xs = np.concatenate([np.linspace(-25, 25, 20001), np.linspace(-1e-7, 1e-7, 201)])
    worst = max(abs(ftanh(x) - math.tanh(x)) / abs(math.tanh(x)) for x in xs if x != 0)
    assert worst <= 4 * ULP
    assert ftanh(0.0) == 0.0 and ftanh(30.0) == 1.0 and ftanh(-30.0) == -1.0


def test_nan_and_infinite_arguments_are_safe():
    # a diverging world must not make the table lookup read outside the table
    assert math.isnan(ftanh(math.nan)) and math.isnan(fexp(math.nan))
    assert ftanh(math.inf) == 1.0 and ftanh(-math.inf) == -1.0 and fexp(-math.inf) == 0.0


def test_exp_is_accurate_up_to_the_overflow_threshold():
    # 709.44 < x <= 709.78 needs 2^1024, which the power-of-two table does not hold
    xs = np.linspace(709.0, 709.78, 2001)
    worst = max(abs(fexp(x) - math.exp(x)) / math.exp(x) for x in xs)
    assert worst <= 2 * ULP


def test_tanh_keeps_the_sign_of_zero():
    assert math.copysign(1.0, ftanh(0.0)) == 1.0
    assert math.copysign(1.0, ftanh(-0.0)) == -1.0


def test_fma_rounds_once():
    from fractions import Fraction

    from counterfault.sim.mathfn import fma

    @njit
    def f(a, b, c):
        return fma(a, b, c)

    a, b, c = 1.0 + 2.0**-30, 1.0 - 2.0**-30, -1.0
    # a*b = 1 - 2^-60 exactly; rounded first it is 1.0 and a*b + c would be 0
    assert f(a, b, c) == float(Fraction(a) * Fraction(b) + Fraction(c)) == -(2.0**-60)
    assert a * b + c == 0.0


def test_the_scalar_versions_with_early_returns_give_the_same_bits():
    from counterfault.sim.mathfn import fexp_b, ftanh_b

    rng = np.random.default_rng(3)
    xs = np.concatenate(
        [
            np.linspace(-750, 720, 40001),
            np.linspace(-0.4, 0.4, 40001),
            rng.normal(0, 30, 20000),
            [0.0, -0.0, 0.34, -0.34, 0.3399999999999999, 19.1, -19.1, 19.099999999999998],
            [-708.0, -708.0000000000001, 709.78, math.inf, -math.inf, math.nan],
        ]
    )
    for x in xs:
        for fast, ref in ((fexp_b, fexp), (ftanh_b, ftanh)):
            a, b = fast(x), ref(x)
            assert (a == b and math.copysign(1, a) == math.copysign(1, b)) or (a != a and b != b)


def test_the_saturated_versions_are_exact_wherever_their_miss_test_is_false():
    # the kernel's saturated variants (sim.saturation) rest on this: no miss, same bits (a
    # miss where the function is at its limit anyway only costs a step of the full body)
    from counterfault.sim.mathfn import fexp_miss, fexp_sat, ftanh_miss, ftanh_sat

    xs = np.concatenate(
        [
            np.linspace(-800, 720, 60001),
            np.linspace(-25, 25, 50001),
            [0.0, -0.0, 19.1, -19.1, 19.099999999999998, -19.099999999999998],
            [-708.0, -707.9999999999999, -708.0000000000001, math.inf, -math.inf, math.nan],
        ]
    )
    for sat, miss, ref in ((fexp_sat, fexp_miss, fexp), (ftanh_sat, ftanh_miss, ftanh)):
        hits = 0
        for x in xs:
            if not miss(x):
                hits += 1
                assert np.float64(sat(x)).tobytes() == np.float64(ref(x)).tobytes(), x
        assert hits > 3000  # the saturated range was visited


def test_pow2n_is_the_exact_power_of_two_in_scalar_and_vector_code():
    # 2^n from its bits replaced a table of the exact powers: it must give the same numbers
    # (bit for bit: the kernel's results did not change), whether or not LLVM vectorises
    # (the table path, taken where the CPU has AVX-512, is checked here on the table itself)
    from counterfault.sim.mathfn import _POW2, pow2, pow2n

    @njit
    def one(x):
        return pow2n(x)

    def loop_of(f):  # a loop over an array, which LLVM may vectorise
        @njit
        def many(xs):
            out = np.empty_like(xs)
            for j in range(xs.shape[0]):
                out[j] = f(xs[j])
            return out

        return many

    many, many_pow2 = loop_of(pow2n), loop_of(pow2)

    ks = np.arange(-1022, 1024, dtype=np.float64)
    want = np.array([2.0 ** int(k) for k in ks])
    assert np.array_equal(many(ks), want)
    assert np.array_equal(many(ks[::-1].copy()), want[::-1])
    assert all(one(k) == w for k, w in zip(ks[::97], want[::97], strict=True))
    assert np.array_equal(_POW2, want)
    assert np.array_equal(many_pow2(ks), want)
