"""The DC motor's reduced model for estimation from a measured log (counterfault.abduction).

The estimator does not integrate the full closed loop at 10 kHz.  It fits the log's *bin
means* (default 1 s) with a model in which the electromechanics is quasi-static and only the
thermal network is integrated (ABDUCTION.md "staged estimator"):

    mean(u)  = R0 (1 + chi_w alpha (T_w - T_ref)) mean(i) + k mean(omega) + FEF2 + FEF3 mean(g_c)
    k mean(i) = mean(M_L) + tau_C f_1 + tau_S f_2 + k_r mean(omega) + J (omega_end - omega_start)/B
    C_w dT_w/dt = mean(i^2) chi_w R0 (1 + alpha (T_w - T_ref)) - (T_w - T_h)/R_wh
    C_h dT_h/dt = eta_h k_r mean(omega^2) + (T_w - T_h)/R_wh - (T_h - T_a)/R_ha

Every parameter above is the *effective* one of the faulty plant (k is k0 - FEF4, k_r is
k_r0 + FMF1, tau_C is tau_C0 + FMF2, R0 is R0 + FEF1); a fault that begins inside the log
makes its parameter (or its size) an array of one value per bin (the estimator's
``share_after``), which every function here takes.  The electrical mean is exact up to the
variation of R(T_w) inside one bin and L di/dt (whose mean over a bin is L (i_end - i_start)/B,
below 1e-6 V here); f_1 = mean(tanh(omega/eps)), f_2 = mean(exp(-(omega/omega_C)^2)
tanh(omega/eps)) are taken on the measured speed smoothed over 20 ms, omega_end and omega_start
on the measured samples at the bin edges.  T_w is never measured: the
electrical equation sees it through R(T_w) (the resistance method) and the thermal link through
the measured housing temperature.  The measured i^2 and omega^2 drive the heating (their sensor
variances subtracted), so the thermal recursion is linear in the temperatures.

This module is plant-specific by design (the rule: plant names only in plants/); the generic
least-squares, priors, covariance and posterior worlds live in counterfault.abduction.estimate.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

#: residual channels of the fit (sensor names of the motor); with the protocol's healthy gate
#: contrast (:func:`with_offsets`) also "g", the voltage balance inside the sector minus outside
CHANNELS = ("u", "i", "T_h")

#: quantities the fit can estimate: plant parameters (effective values) and additive faults
PARAMETERS = (
    "R0",
    "alpha_cu",
    "k",
    "tau_C",
    "k_r",
    "tau_S",
    "J",
    "R_wh",
    "R_ha",
    "C_w",
    "C_h",
    "eta_h",
    "chi_w",
)
ADDITIVE_FAULTS = ("FEF2", "FEF3")
SECTOR_FAULTS = ("FEF3",)

#: candidate fault -> (the parameter whose effective value carries it, sign):
#: effective = healthy + sign * magnitude
LINKS = {"FEF1": ("R0", 1.0), "FEF4": ("k", -1.0), "FMF1": ("k_r", 1.0), "FMF2": ("tau_C", 1.0)}


def timed_extra(F: Features) -> dict[str, dict[str, float]]:
    """Quantities fitted beside a fault that begins inside the log (fault -> {name: sd of
    its normal prior about 0}): what the fault moves in the bin means besides its modelled
    effect.  A sector drop (FEF3) ripples the current with the rotor angle, and at a
    constant speed the 1 kHz samples see fixed angles: their bin means of u and i differ
    from the time means by an amount proportional to the drop (alias_u [V/V], alias_i
    [A/V]).  Over the whole log k and R0
    take it (FEF3 = 0.3 V from the start: every channel white, structure <= 0.4); from
    100 s they cannot (the bins before the onset fix them: the current's structure 18).
    Fitted only beside the gate channel (a diagnosis' protocol offsets), which sizes the
    drop: without it alias_u trades off with the drop itself (0.14 V for 0.3 V).  Measured
    on FEF3 logs: alias_u -0.05 to 0.015, alias_i 0.008 to 0.034; the priors' sd of 0.1
    keep a brush drop outside the sector (FEF2) from passing for a tiny sector drop with
    a huge alias (alias_u 215 took a 0.02 V FEF2 to FEF3 at P 0.51 without them)."""
    return {"FEF3": {"alias_u": 0.1, "alias_i": 0.1}} if F.goff is not None else {}


#: faults the reduced model cannot see in bin means (their magnitudes rest on the scenario)
UNSEEN = ("FMF3", "FMF4")

#: parameters whose healthy value carries a prior by default (relative half-width, uniform);
#: the randomisation range of the paper (+-25 %) unless the scenario sets its own
DEFAULT_TOLERANCE = 0.25
UNCERTAIN = (
    "R0",
    "L",
    "k",
    "J",
    "alpha_cu",
    "tau_C",
    "k_r",
    "tau_S",
    "omega_C",
    "R_wh",
    "R_ha",
    "C_w",
    "C_h",
    "eta_h",
    "chi_w",
)
#: priors other than DEFAULT_TOLERANCE.  chi_w, the share of R0 in the winding's copper
#: (the rest: graphite brushes, commutator, leads, at no node's temperature), is 1 in the
#: simulated motor; its prior is a model-form allowance.  Without it the resistance method
#: ties T_w to R(t) through all of R0: a brush drop that grows with the current (0.04 V/A,
#: about 12 % of R0) was fitted with white residuals and a T_w band that missed the truth by
#: up to 9 % of the rise on 4 of 10 logs; with it chi_w came out 0.89-0.92 +- 0.05 and every
#: band covered (benchmarks/diagnose.py's brush_current kind).  The log determines chi_w to
#: about +-0.05 (the housing temperature measures the heat, the voltage the resistance), so
#: the prior's width matters little; above 1 it stands for heat the copper model misses.
TOLERANCES = {"chi_w": 0.15}

#: model-form alternatives the estimator fits beside this model when it reports the hidden
#: temperatures (counterfault.abduction.estimate, Bayesian model averaging at even prior
#: odds): name -> ({extra quantity: (prior centre, relative tolerance)}, what it stands for).
#: The housing temperature and the resistance see the winding through a two-node network;
#: a real winding has insulation, slot liners and iron between the copper and the housing.
#: On logs from a motor with a third node (benchmarks/diagnose.py's third_node kind: half of
#: C_w again between two halves of R_wh) the two-node fit was accepted on 5 of 10 300 s logs
#: with T_w up to 10 % of the rise off and bands that covered 3-42 % of the bins; the
#: three-node fit took the evidence on all 8 such logs tried (log Bayes factors 7.7-91) and
#: the mixed bands covered 100 % of the bins (a prototype with the split misplaced, 0.3 or
#: 0.75 of R_wh: 89-100 %), while on 8 in-model logs its factor was -2.5 to -15 (the bands
#: 5-12 % wider).  s_m's prior: log-normal about 0.5, 2 sd reaching 0.17-1.5; a middle node
#: whose time constant is under 2 B / MAX_SUB is massless.
MODEL_FORMS = {
    "three_node": (
        {"s_m": (0.5, 0.95)},
        "a third thermal node between winding and housing (capacity s_m C_w, R_wh split"
        " evenly on its two sides)",
    )
}


def tolerances() -> dict[str, float]:
    """Relative half-width of each uncertain parameter's healthy-value prior (uniform)."""
    return {p: TOLERANCES.get(p, DEFAULT_TOLERANCE) for p in UNCERTAIN}


def single_speed_note(features: Features) -> str | None:
    """The caveat ABDUCTION.md asks for: at one speed only tau_C + k_r omega is identified."""
    w = np.abs(features.w[features.use])
    if w.size and (np.percentile(w, 95) - np.percentile(w, 5)) < 0.2 * max(np.median(w), 1e-9):
        return (
            "the log visits one speed only: Coulomb (FMF2) and viscous (FMF1) friction are"
            " identified only as their sum tau_C + k_r*omega; their split rests on the declared"
            " candidate faults and the healthy-value priors"
        )
    return None


@dataclass(frozen=True)
class Features:
    """Bin means of the measured channels and the known inputs (one entry per bin)."""

    B: float
    t: np.ndarray  # bin starts [s]
    u: np.ndarray
    ie: np.ndarray  # current and speed over the voltage samples the electrical means use
    we: np.ndarray
    i: np.ndarray
    i2: np.ndarray
    w: np.ndarray
    w2: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    dw: np.ndarray  # (omega_end - omega_start) / B [rad/s^2], the samples at the edges
    dws: np.ndarray  # ... of the speed smoothed over 200 ms: the acceleration's trend
    J0: float  # the nominal inertia: the coefficient of the speed ripple at the edges
    gc: np.ndarray
    Th: np.ndarray
    ML: np.ndarray
    Ta: np.ndarray
    sig_u: np.ndarray
    sig_i: np.ndarray
    sig_T: np.ndarray
    use: np.ndarray  # bins used in the electromechanical residuals (not start-up)
    use_u: np.ndarray  # ... and in the electrical one (some voltage samples left)
    T_ref: float
    Tw0: float
    Th0: float
    # the sector-gate contrast (with a sector candidate): per bin, the mean of u, i and omega
    # over the samples inside the sector minus that outside, the contrast's standard error,
    # the bins that hold enough of both; ``goff`` / ``gvar`` the protocol's healthy contrast
    # of the voltage balance and its variance (from the calibration's healthy logs: the
    # channel "g" is fitted only with them)
    gdu: np.ndarray | None = None
    gdi: np.ndarray | None = None
    gdw: np.ndarray | None = None
    gsig: np.ndarray | None = None
    use_g: np.ndarray | None = None
    goff: np.ndarray | None = None
    gvar: np.ndarray | None = None


#: the least share of the current's naive within-bin standard error its bin mean is taken to
#: carry (the aliased ripple; measured 0.4-0.8 from sub-bin means on the motor's logs)
RIPPLE_SHARE = 0.4

#: fewest samples inside (and outside) the sector for a bin's gate contrast
GATE_MIN_SAMPLES = 5


def with_offsets(F: Features, offsets: Mapping[str, object]) -> Features:
    """``F`` with the protocol's healthy gate contrast (``offsets["gate"]``, per bin [V], and
    ``offsets["gate_var"]`` its variance [V^2]) set, so that the fit carries the channel
    "g"; ``F`` itself where there is none or ``F`` has no sector features."""
    off = offsets.get("gate")
    if off is None or F.gdu is None:
        return F
    from dataclasses import replace

    n = F.gdu.size
    goff = np.asarray(off, dtype=float)
    gvar = np.asarray(offsets.get("gate_var", np.zeros(n)), dtype=float)
    if goff.shape != (n,) or gvar.shape != (n,):
        raise ValueError(
            f"the protocol's gate offsets hold {goff.size} bins, the log {n}: calibrate for"
            " this test's duration and bin width"
        )
    use_g = F.use_g & np.isfinite(goff) & np.isfinite(gvar)
    return replace(F, goff=np.nan_to_num(goff), gvar=np.nan_to_num(gvar), use_g=use_g)


#: a parameter is fitted only where the log can move it by at least this many prior sds
#: (its Fisher information over the torque balance, in prior-sd units, at least 1)
HELD_INFORMATION = 1.0


def held_parameters(
    F: Features, nominal: Mapping[str, float], tolerance: Mapping[str, float]
) -> tuple[str, ...]:
    """The torque balance's parameters the log cannot inform: J where the speed's trend has no
    acceleration, tau_S where the speed stays far from zero (their regressors ``dws`` and
    ``f2`` are then near zero); held at their nominal values.  Fitted on the samples' speed
    ripple, J came out at 0.45 J0 on the constant-speed overheating log, and a J fitted within
    its prior alone put some analyst worlds of a 20 s angle-ripple log beyond the engine's
    RK4 bound (the friction mode scales with 1 / J)."""
    use = F.use
    k = abs(nominal["k"])
    wt = 1.0 / (k * F.sig_i[use])
    # what the other friction terms (tau_C f_1, k_r omega) cannot take: at one low speed the
    # Stribeck shape f_2 is a constant share of f_1 (0.91 at 1.5 rad/s), and fitting tau_S
    # beside tau_C only spreads their sum over a ridge
    A = np.column_stack([F.f1[use], F.w[use]]) * wt[:, None]
    out = []
    for name, reg in (("J", F.dws), ("tau_S", F.f2)):
        sd = abs(nominal[name]) * tolerance.get(name, 0.0) / math.sqrt(3.0)
        y = reg[use] * wt
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        info = float(np.sum((sd * (y - A @ coef)) ** 2))
        if info < HELD_INFORMATION:
            out.append(name)
    return tuple(out)


def gate_pattern(v: Mapping[str, float], F: Features) -> np.ndarray | None:
    """The gate contrast of the voltage balance under the values ``v``, per bin [V]: what
    the brush drop inside the sector (FEF3) adds, plus what the protocol leaves on a healthy
    motor (NaN where a bin has too few samples; None without sector features).  At 2000 rpm
    a 1 kHz log samples 30 fixed angles a turn, and the position loop's response to the
    encoder's quantum is locked to them: the healthy contrast is about 5 mV, the same on every
    healthy log of the protocol (4.6-5.4 mV over five parameter draws, 0.6 mV standard error
    each), so the calibration measures it and the fit subtracts it."""
    if F.gdu is None:
        return None
    R = resistance(v, F)
    out = F.gdu - R * F.gdi - v["k"] * F.gdw
    return np.where(F.use_g, out, np.nan)


def _held_index(t_src: np.ndarray, t: np.ndarray) -> np.ndarray | slice:
    """Index of the sample of a channel sampled at ``t_src`` held at each time of ``t`` (the
    last one at or before it, the first before the first); all of them where the two time
    bases are one (a log resampled onto one time base)."""
    if t_src.shape == t.shape and np.array_equal(t_src, t):
        return slice(None)
    return np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 1)


def _bin_sums_kernel():
    import numba

    @numba.njit(cache=True, nogil=True)
    def bin_sums(t, x, t0, B, n):
        # what np.bincount(k, weights) computes, the same way: each bin's samples added in
        # the order they come, so the sums are the same doubles (~15x faster: one pass, no
        # index, mask or product arrays)
        cnt = np.zeros(n)
        s = np.zeros(n)
        s2 = np.zeros(n)
        for j in range(t.shape[0]):
            v = math.floor((t[j] - t0) / B)
            if v >= 0.0 and v < n:
                k = int(v)
                xj = x[j]
                cnt[k] += 1.0
                s[k] += xj
                s2[k] += xj * xj
        return cnt, s, s2

    return bin_sums


_BIN_SUMS = None


def _bin_mean(t: np.ndarray, x: np.ndarray, t0: float, B: float, n: int) -> tuple:
    """Per bin of width ``B`` from ``t0``: the mean of ``x``, its variance, the sample count."""
    global _BIN_SUMS
    if _BIN_SUMS is None:
        _BIN_SUMS = _bin_sums_kernel()
    cnt, s, s2 = _BIN_SUMS(
        np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(x, dtype=float), t0, B, n
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        m = s / cnt
        var = np.maximum(s2 / cnt - m * m, 0.0)
    return m, var, cnt


def features(
    log,
    profiles: Mapping[str, object],
    params: Mapping[str, float],
    sigma: Mapping[str, float],
    *,
    duration: float,
    quanta: Mapping[str, float] | None = None,
    sector: bool = False,
    bin_width: float = 1.0,
    t0: float = 0.0,
    initial: Mapping[str, float] | None = None,
    skip: float = 2.0,
) -> Features:
    """Bin the log: ``profiles`` are the scenario's known inputs (M_L, T_a), ``params`` the
    nominal parameters (for eps, omega_C, T_ref and the sector shapes), ``sigma`` the sensor
    noise standard deviations (their variances are removed from mean squares), ``quanta`` the
    sensor quanta (the encoder's), ``sector`` whether a sector fault is a candidate."""
    quanta = dict(quanta or {})
    B = float(bin_width)
    n = int(math.floor(duration / B + 1e-9))
    if n < 10:
        raise ValueError(
            f"the log covers {n} bins of {B:g} s: at least 10 are needed for an estimate"
        )
    ch = log.channels
    tu, u = ch["u"].t, ch["u"].values
    ti, i = ch["i"].t, ch["i"].values
    tw, w = ch["omega"].t, ch["omega"].values
    tth, th = ch["theta"].t, ch["theta"].values
    # The electrical equation holds sample by sample, so its bin means may be taken over any
    # subset of the voltage samples.  With a sector fault (FEF3) among the candidates, samples
    # whose measured angle lies within 3 sigma (noise and quantisation) of a sector edge are
    # left out: the rotor sticks at the edge, where the measured gate is a coin flip (measured:
    # FEF3 2.79 V instead of 2.00 V with every sample, 2.02 V on the true angle).
    q = float(quanta.get("theta", 0.0))
    # the encoder floors: its reading is q/2 low on average
    th_u = th[_held_index(tth, tu)] + 0.5 * q
    dist = np.abs(wrap_pi(th_u - params["fef3_theta0"]))
    g = (dist <= params["fef3_delta"]).astype(float)
    keep = np.ones(tu.shape, dtype=bool)
    if sector:
        edge = 3.0 * math.sqrt(sigma.get("theta", 0.0) ** 2 + q * q / 12.0) + 1e-6
        keep = np.abs(dist - params["fef3_delta"]) > edge
    i_u = i[_held_index(ti, tu)]
    w_u = w[_held_index(tw, tu)]
    tk, uk, ik, wk = tu[keep], u[keep], i_u[keep], w_u[keep]
    mu, vu, cu = _bin_mean(tk, uk, t0, B, n)
    mie, vie, cie = _bin_mean(tk, ik, t0, B, n)
    mwe, _, _ = _bin_mean(tk, wk, t0, B, n)
    gc, _, _ = _bin_mean(tk, g[keep], t0, B, n)
    # the voltage balance at the nominal R0 and k, sample by sample (its spread within a bin)
    ek = uk - params["R0"] * ik - params["k"] * wk
    gc = np.nan_to_num(gc)
    # what does not depend on the sector choice: binned once per log and settings (a
    # diagnosis asks for both choices of every log; the same doubles either way)
    ml, ta = profiles["M_L"], profiles["T_a"]
    key = (id(log), id(ml), id(ta), B, n, t0, params["eps"], params["omega_C"])
    hit = _SHARED_MEMO.get(key)
    if hit is not None and hit[0] is log and hit[1] is ml and hit[2] is ta:
        shared = hit[3]
    else:
        shared = _shared_bins(log, profiles, params, t0, B, n)
        _SHARED_MEMO[key] = (log, ml, ta, shared)
        while len(_SHARED_MEMO) > 8:
            _SHARED_MEMO.pop(next(iter(_SHARED_MEMO)))
    mi, vi, ci, mi2, mw, cw, mw2, f1, f2, edges, dw, dws, mT, cT, ML, Ta = shared
    for name, c in (
        ("u", np.bincount(np.clip(((tu - t0) // B).astype(np.int64), 0, n - 1), minlength=n)),
        ("i", ci),
        ("omega", cw),
        ("T_h", cT),
    ):
        empty = np.flatnonzero(c == 0)
        if empty.size:
            raise ValueError(
                f"channel {name!r} has no sample in the bin at t = {t0 + B * empty[0]:g} s"
            )
    gate = {}
    if sector:
        gk = g[keep] > 0.5
        parts = {}
        for side, m in (("in", gk), ("out", ~gk)):
            tt = tk[m]
            mu_, _, c_ = _bin_mean(tt, uk[m], t0, B, n)
            mi_, _, _ = _bin_mean(tt, ik[m], t0, B, n)
            mw_, _, _ = _bin_mean(tt, wk[m], t0, B, n)
            _, ve_, _ = _bin_mean(tt, ek[m], t0, B, n)
            parts[side] = (mu_, mi_, mw_, ve_, c_)
        (ui, ii, wi, vi_, ci_), (uo, io, wo, vo_, co_) = parts["in"], parts["out"]
        use_g = (ci_ >= GATE_MIN_SAMPLES) & (co_ >= GATE_MIN_SAMPLES) & (np.arange(n) * B >= skip)
        with np.errstate(invalid="ignore", divide="ignore"):
            gsig = np.sqrt(vi_ / ci_ + vo_ / co_)
            floor = max(sigma.get("u", 0.0), 1e-4) * np.sqrt(1.0 / ci_ + 1.0 / co_)
            gsig = np.maximum(gsig, floor)
        gate = dict(
            gdu=np.where(use_g, ui - uo, 0.0),
            gdi=np.where(use_g, ii - io, 0.0),
            gdw=np.where(use_g, wi - wo, 0.0),
            gsig=np.where(use_g, gsig, 1.0),
            use_g=use_g,
        )
    s_u, s_i, s_T = sigma.get("u", 0.0), sigma.get("i", 0.0), sigma.get("T_h", 0.0)
    # the electrical residual's spread: u, R i and k omega vary together within a bin (the
    # controller moves them, the speed sweeps on a reversing profile), so the bin's standard
    # error is that of u - R0 i - k omega, not of u alone (without k omega it was twice the
    # noise on the reversing profile: normalised RMS 0.5 on healthy logs)
    _, vd, _ = _bin_mean(tk, ek, t0, B, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        sig_u = np.maximum(np.sqrt(vd / cu), max(s_u, 1e-4) / np.sqrt(cu))
    # the torque balance's bin error is the sensors' noise: the current's (its mean over the
    # bin) and the speed's at the two edges (through J (omega_end - omega_start) / B); the
    # current's spread within a bin is the loop's real ripple, which the mean takes exactly
    # (measured: the bin residuals at the true parameters 6.9e-4 A against 7.1e-4 A from this;
    # the spread within the bin gave 1.7e-3 A on a healthy log, 7.9e-4 A with R0 tripled)
    s_w = max(sigma.get("omega", 0.0), 1e-6)
    sig_i = np.sqrt(
        max(s_i, 1e-5) ** 2 / ci + 2.0 * (params["J"] * s_w / (abs(params["k"]) * B)) ** 2
    )
    # ... but no less than RIPPLE_SHARE of the ripple's naive standard error: a current that
    # ripples strongly inside the bin (a 2 V sector drop at 1.5 rad/s) is sampled at 1 kHz, and
    # the samples' mean misses the time mean by an aliased part of the ripple (the standard
    # error of the bin mean from ten sub-bins was 0.4-0.8 of the naive one on the motor's logs;
    # without this floor the angle-ripple estimates took k to 1.1-1.8 k0 along the k-tau_C
    # ridge of a low-speed log)
    sig_i = np.maximum(sig_i, RIPPLE_SHARE * np.sqrt(vi / ci))
    sig_T = np.full(n, max(s_T, 1e-3)) / np.sqrt(cT)
    init = dict(initial or {})
    Tw0 = float(init.get("T_w", Ta[0]))
    Th0 = float(init.get("T_h", Ta[0]))
    use = np.arange(n) * B >= skip
    use_u = use & (cu >= 10)
    return Features(
        B,
        edges[:-1],
        np.where(cu > 0, mu, 0.0),
        np.where(cu > 0, mie, 0.0),
        np.where(cu > 0, mwe, 0.0),
        mi,
        mi2 - s_i**2,
        mw,
        mw2 - sigma.get("omega", 0.0) ** 2,
        f1,
        f2,
        dw,
        dws,
        float(params["J"]),
        gc,
        mT,
        ML,
        Ta,
        sig_u,
        sig_i,
        sig_T,
        use,
        use_u,
        float(params["T_ref"]),
        Tw0,
        Th0,
        **gate,
    )


#: the sector-independent bins of the last logs: key -> (log, M_L, T_a, arrays)
_SHARED_MEMO: dict[tuple, tuple] = {}


def _shared_bins(log, profiles, params, t0: float, B: float, n: int) -> tuple:
    ch = log.channels
    ti, i = ch["i"].t, ch["i"].values
    tw, w = ch["omega"].t, ch["omega"].values
    tT, Th = ch["T_h"].t, ch["T_h"].values
    mi, vi, ci = _bin_mean(ti, i, t0, B, n)
    mi2, _, _ = _bin_mean(ti, i * i, t0, B, n)
    mw, _, cw = _bin_mean(tw, w, t0, B, n)
    mw2, _, _ = _bin_mean(tw, w * w, t0, B, n)
    # smoothed speed (20 ms) for the friction shape functions
    rate_w = (len(tw) - 1) / (tw[-1] - tw[0])
    m = max(1, int(round(0.02 * rate_w)))
    ws = np.convolve(w, np.ones(m) / m, mode="same") if m > 1 else w
    eps, wc = params["eps"], params["omega_C"]
    th_ = np.tanh(ws / eps)
    f1, _, _ = _bin_mean(tw, th_, t0, B, n)
    f2, _, _ = _bin_mean(tw, np.exp(-((ws / wc) ** 2)) * th_, t0, B, n)
    edges = t0 + B * np.arange(n + 1)
    # the speed at the bin edges from the measured samples themselves, not the smoothed
    # speed: the rotor's speed ripple is real (the loop's response to the encoder's quantum,
    # a few rad/s a sample at 2000 rpm), and J (omega_end - omega_start) / B holds for the
    # instantaneous speeds; the 20 ms smoothing left 2.7e-3 A of torque-balance error a bin on a
    # healthy 300 s log, the samples 6.9e-4 A (sensor noise alone: 7.1e-4 A)
    w_edge = np.interp(edges, tw, w)
    dw = np.diff(w_edge) / B
    # the acceleration's trend (the speed smoothed over 200 ms: the ripple gone): the inertia
    # J is fitted on it alone, the ripple's share J (omega_end - omega_start) keeps the
    # nominal J. Fitted on the samples' differences J came out at 0.45 J0 +- 0.04 J0 on the
    # constant-speed overheating log (the 1 kHz samples of the current alias the ripple)
    m2 = max(1, int(round(0.2 * rate_w)))
    dws = np.diff(_interp_smoothed(edges, tw, w, m2)) / B
    mT, _, cT = _bin_mean(tT, Th, t0, B, n)
    tfine = t0 + B * (np.arange(n)[:, None] + (np.arange(20)[None, :] + 0.5) / 20)
    ML = np.asarray(profiles["M_L"](tfine.ravel())).reshape(n, 20).mean(1)
    Ta = np.asarray(profiles["T_a"](tfine.ravel())).reshape(n, 20).mean(1)
    out = (mi, vi, ci, mi2, mw, cw, mw2, f1, f2, edges, dw, dws, mT, cT, ML, Ta)
    for a in out:
        a.setflags(write=False)
    return out


def _interp_smoothed(x: np.ndarray, t: np.ndarray, w: np.ndarray, m: int) -> np.ndarray:
    """``np.interp(x, t, np.convolve(w, np.ones(m) / m, mode="same"))``, the moving average
    taken only at the samples the interpolation reads (two per point: a 200-sample average of
    a 1200 s log at 1 kHz was 1 s of a first diagnosis for 2402 values).  Each is the dot
    product np.convolve takes for it (numpy's correlate: the window's samples in order, the
    same BLAS dot), so the values are the same doubles (tested)."""
    if m <= 1:
        return np.interp(x, t, w)
    n = w.size
    j = np.clip(np.searchsorted(t, x, side="right") - 1, 0, n - 1)
    need = np.unique(np.concatenate([j, np.minimum(j + 1, n - 1)]))
    v = np.ones(m) / m
    c = (m - 1) // 2
    ws = np.empty(need.size)
    for q, i in enumerate(need):
        lo, hi = max(0, i + c - m + 1), min(n, i + c + 1)
        ws[q] = np.dot(w[lo:hi], v[: hi - lo])
    return np.interp(x, t[need], ws)


def wrap_pi(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi) (vectorised; the kernel's scalar wrap is the reference)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _thermal_kernel():
    import numba

    @numba.njit(cache=True, nogil=True)
    def thermal(R0, al, Tref, Rwh, Rha, Cw, Ch, eh, kv, i2, w2, Ta, Tw0, Th0, B, sub):
        # RK4 on the two-node network (R0 and kv per bin: a fault may begin inside the log);
        # the conductances and inverse capacities are taken once
        # (a product instead of a division in every stage: 2.2x faster, measured)
        n = i2.shape[0]
        Twm = np.empty(n)
        Thm = np.empty(n)
        Tw = Tw0
        Th = Th0
        h = B / sub
        gwh = 1.0 / Rwh
        gha = 1.0 / Rha
        cw = 1.0 / Cw
        ch = 1.0 / Ch
        hh = 0.5 * h
        h6 = h / 6.0
        s2 = 0.5 / sub
        for k in range(n):
            sw = 0.0
            sh = 0.0
            a = i2[k] * R0[k]
            aa = a * al
            a0 = a - aa * Tref
            q = eh * kv[k] * w2[k]
            ta = Ta[k]
            for _ in range(sub):
                a1 = (a0 + aa * Tw - (Tw - Th) * gwh) * cw
                b1 = (q + (Tw - Th) * gwh - (Th - ta) * gha) * ch
                w2_ = Tw + hh * a1
                h2_ = Th + hh * b1
                a2 = (a0 + aa * w2_ - (w2_ - h2_) * gwh) * cw
                b2 = (q + (w2_ - h2_) * gwh - (h2_ - ta) * gha) * ch
                w3_ = Tw + hh * a2
                h3_ = Th + hh * b2
                a3 = (a0 + aa * w3_ - (w3_ - h3_) * gwh) * cw
                b3 = (q + (w3_ - h3_) * gwh - (h3_ - ta) * gha) * ch
                w4_ = Tw + h * a3
                h4_ = Th + h * b3
                a4 = (a0 + aa * w4_ - (w4_ - h4_) * gwh) * cw
                b4 = (q + (w4_ - h4_) * gwh - (h4_ - ta) * gha) * ch
                Twn = Tw + h6 * (a1 + 2 * a2 + 2 * a3 + a4)
                Thn = Th + h6 * (b1 + 2 * b2 + 2 * b3 + b4)
                sw += (Tw + Twn) * s2
                sh += (Th + Thn) * s2
                Tw = Twn
                Th = Thn
            Twm[k] = sw
            Thm[k] = sh
        return Twm, Thm

    return thermal


#: the most RK4 sub-steps per bin the three-node network takes; a middle node lighter than
#: that resolves (time constant under 2 B / MAX_SUB) is taken as massless (quasi-static)
MAX_SUB = 64


def _thermal3_kernel():
    import numba

    @numba.njit(cache=True, nogil=True, inline="always")
    def rates(Tw, Tm, Th, a0, aa, q, ta, g, gha, cw, cm, ch):
        # dT/dt of winding, middle node (0 where massless: cm = 0) and housing
        return (
            (a0 + aa * Tw - (Tw - Tm) * g) * cw,
            ((Tw - Tm) - (Tm - Th)) * g * cm,
            (q + (Tm - Th) * g - (Th - ta) * gha) * ch,
        )

    @numba.njit(cache=True, nogil=True)
    def thermal3(R0, al, Tref, Rwh, Rha, Cw, Ch, eh, kv, sm, i2, w2, Ta, Tw0, Th0, B):
        # the three-node ladder (MODEL_FORMS["three_node"]): winding, a middle node of
        # capacity sm C_w, housing; R_wh split evenly on either side of the middle node
        n = i2.shape[0]
        Twm = np.empty(n)
        Thm = np.empty(n)
        g = 2.0 / Rwh  # each half of R_wh
        gha = 1.0 / Rha
        cw = 1.0 / Cw
        ch = 1.0 / Ch
        Cm = sm * Cw
        tau = Cm / (2.0 * g)
        need = 2.0 * B / tau if tau > 0.0 else math.inf  # sub-steps: h at most tau / 2
        massless = not need <= MAX_SUB  # (a NaN too: no sub-step count from it)
        sub = 4 if massless else max(4, int(math.ceil(need)))
        cm = 0.0 if massless else 1.0 / Cm
        h = B / sub
        hh = 0.5 * h
        h6 = h / 6.0
        s2 = 0.5 / sub
        Tw = Tw0
        Th = Th0
        Tm = 0.5 * (Tw0 + Th0)
        for k in range(n):
            sw = 0.0
            sh = 0.0
            a = i2[k] * R0[k]
            aa = a * al
            a0 = a - aa * Tref
            q = eh * kv[k] * w2[k]
            ta = Ta[k]
            for _ in range(sub):
                if massless:  # the middle node at the mean of its neighbours
                    Tm = 0.5 * (Tw + Th)
                a1, m1, b1 = rates(Tw, Tm, Th, a0, aa, q, ta, g, gha, cw, cm, ch)
                w_, h_ = Tw + hh * a1, Th + hh * b1
                m_ = 0.5 * (w_ + h_) if massless else Tm + hh * m1
                a2, m2, b2 = rates(w_, m_, h_, a0, aa, q, ta, g, gha, cw, cm, ch)
                w_, h_ = Tw + hh * a2, Th + hh * b2
                m_ = 0.5 * (w_ + h_) if massless else Tm + hh * m2
                a3, m3, b3 = rates(w_, m_, h_, a0, aa, q, ta, g, gha, cw, cm, ch)
                w_, h_ = Tw + h * a3, Th + h * b3
                m_ = 0.5 * (w_ + h_) if massless else Tm + h * m3
                a4, m4, b4 = rates(w_, m_, h_, a0, aa, q, ta, g, gha, cw, cm, ch)
                Twn = Tw + h6 * (a1 + 2 * a2 + 2 * a3 + a4)
                Thn = Th + h6 * (b1 + 2 * b2 + 2 * b3 + b4)
                Tm = Tm + h6 * (m1 + 2 * m2 + 2 * m3 + m4)
                sw += (Tw + Twn) * s2
                sh += (Th + Thn) * s2
                Tw = Twn
                Th = Thn
            Twm[k] = sw
            Thm[k] = sh
        return Twm, Thm

    return thermal3


_THERMAL = None
_THERMAL3 = None
#: the last thermal runs: (id(features), its parameters) -> (features, T_w, T_h)
#: (one per thread: a diagnosis' calibration fits its logs on threads of their own)
_MEMO = threading.local()


def hidden(v: Mapping[str, float | np.ndarray], F: Features) -> dict[str, np.ndarray]:
    """Bin means of the hidden temperatures T_w and T_h [K] under the values ``v`` (with
    ``s_m`` among them: the three-node form of MODEL_FORMS).  R0, chi_w and k_r may be
    arrays of one value per bin (a fault that begins or ends inside the log); a constant
    array gives the same doubles as the scalar."""
    global _THERMAL, _THERMAL3
    # the winding's own resistance chi_w R0 (1 + alpha (T_w - T_ref)) heats it
    n = F.i2.shape[0]
    R0w = v["R0"] * v["chi_w"]
    kv = v["k_r"]
    par = (v["alpha_cu"], v["R_wh"], v["R_ha"], v["C_w"], v["C_h"], v["eta_h"])
    sm = v.get("s_m")  # the three-node form's middle capacity share (MODEL_FORMS)
    key = (id(F), *par, sm, _key(R0w), _key(kv))
    memo = getattr(_MEMO, "hidden", None)
    if memo is None:
        memo = _MEMO.hidden = {}
    hit = memo.get(key)
    if hit is not None and hit[0] is F:
        return {"T_w": hit[1], "T_h": hit[2]}
    al, Rwh, Rha, Cw, Ch, eh = par
    R0w = _per_bin(R0w, n)
    kv = _per_bin(kv, n)
    if sm is None:
        if _THERMAL is None:
            _THERMAL = _thermal_kernel()
        Twm, Thm = _THERMAL(
            R0w, al, F.T_ref, Rwh, Rha, Cw, Ch, eh, kv, F.i2, F.w2, F.Ta, F.Tw0, F.Th0, F.B, 4
        )
    else:
        if _THERMAL3 is None:
            _THERMAL3 = _thermal3_kernel()
        Twm, Thm = _THERMAL3(
            R0w, al, F.T_ref, Rwh, Rha, Cw, Ch, eh, kv, sm, F.i2, F.w2, F.Ta, F.Tw0, F.Th0, F.B
        )
    Twm.setflags(write=False)
    Thm.setflags(write=False)
    # a finite-difference Jacobian moves one fitted quantity at a time: those the thermal
    # network does not read (k, tau_C, the brush drops) reuse the base point's temperatures
    memo[key] = (F, Twm, Thm)
    while len(memo) > 32:
        memo.pop(next(iter(memo)))
    return {"T_w": Twm, "T_h": Thm}


def _key(a: float | np.ndarray) -> float | bytes:
    """A memo key of a per-bin value: the value itself where it is one for every bin (a
    scalar costs nothing: the whole-log fits call this a hundred thousand times)."""
    if isinstance(a, float) or np.ndim(a) == 0:
        return float(a)
    a0 = float(a[0])
    return a0 if bool(np.all(a == a0)) else np.ascontiguousarray(a, dtype=float).tobytes()


def _per_bin(a: float | np.ndarray, n: int) -> np.ndarray:
    """``a`` as one contiguous float per bin (the same doubles)."""
    if np.ndim(a) == 0:
        return np.full(n, float(a))
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))


def resistance(v: Mapping[str, float], F: Features) -> np.ndarray:
    """The terminal resistance per bin [ohm]: R0 (1 + chi_w alpha (T_w - T_ref)), the
    winding's share chi_w of R0 at the bin's mean T_w, the rest at T_ref."""
    T_w = hidden(v, F)["T_w"]
    return v["R0"] * (1.0 + v["chi_w"] * v["alpha_cu"] * (T_w - F.T_ref))


def predict(v: Mapping[str, float], F: Features) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(measured, model) bin means of each residual channel under the values ``v``."""
    hid = hidden(v, F)
    R = resistance(v, F)
    fef3 = v.get("FEF3", 0.0)
    u_model = R * F.ie + v["k"] * F.we + v.get("FEF2", 0.0) + fef3 * F.gc
    u_model = u_model + v.get("alias_u", 0.0) * fef3
    torque = F.ML + v["tau_C"] * F.f1 + v["tau_S"] * F.f2 + v["k_r"] * F.w
    torque = torque + v["J"] * F.dws + F.J0 * (F.dw - F.dws)
    i_model = torque / v["k"] + v.get("alias_i", 0.0) * fef3
    out = {"u": (F.u, u_model), "i": (F.i, i_model), "T_h": (F.Th, hid["T_h"])}
    if F.goff is not None:  # the gate contrast: the drop inside the sector, over the healthy one
        g_model = R * F.gdi + v["k"] * F.gdw + F.goff + v.get("FEF3", 0.0)
        out["g"] = (F.gdu, g_model)
    return out


def residuals(v: Mapping[str, float], F: Features) -> dict[str, np.ndarray]:
    """Normalised residuals (measured - model) / sigma of each channel, per used bin."""
    p = predict(v, F)
    return {
        "u": ((p["u"][0] - p["u"][1]) / F.sig_u)[F.use_u],
        "i": ((p["i"][0] - p["i"][1]) / F.sig_i)[F.use],
        "T_h": (p["T_h"][0] - p["T_h"][1]) / F.sig_T,
    } | (
        {}
        if "g" not in p
        else {"g": ((p["g"][0] - p["g"][1]) / np.sqrt(F.gsig**2 + F.gvar))[F.use_g]}
    )


def start_values(F: Features, nominal: Mapping[str, float], fit: list[str]) -> dict[str, float]:
    """Closed-form equation-error start values (numpy.linalg.lstsq) for k, R_cold and the
    friction sum; everything else starts at its nominal value."""
    out = dict(nominal)
    use = F.use
    # torque balance at the bins used: k i - k_r omega - tau_C f1 = M_L + tau_S f2 + J dw
    y = F.ML[use] + nominal["tau_S"] * F.f2[use] + F.J0 * F.dw[use]
    A = np.column_stack([F.i[use], -F.f1[use], -F.w[use]])
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    k, tc, kr = sol
    if "k" in fit and k > 0:
        out["k"] = float(k)
    if "tau_C" in fit and "k_r" in fit:
        # at one speed only their sum is seen: keep tau_C at its prior, put the rest in k_r
        tf = tc * np.mean(F.f1[use]) + kr * np.mean(F.w[use])
        kr2 = (tf - nominal["tau_C"] * np.mean(F.f1[use])) / max(np.mean(F.w[use]), 1e-9)
        if kr2 > 0:
            out["k_r"] = float(kr2)
    elif "k_r" in fit:
        kr2 = (np.mean(out["k"] * F.i[use] - y) - nominal["tau_C"] * np.mean(F.f1[use])) / max(
            np.mean(np.abs(F.w[use])), 1e-9
        )
        if kr2 > 0:
            out["k_r"] = float(kr2)
    elif "tau_C" in fit:
        tc2 = np.mean((out["k"] * F.i[use] - y - nominal["k_r"] * F.w[use]) * np.sign(F.f1[use]))
        if tc2 > 0:
            out["tau_C"] = float(tc2)
    # the first bins, still at ambient: u = R_cold i + k omega
    first = np.flatnonzero(F.use_u)[:5]
    r = (F.u[first] - out["k"] * F.we[first]) / np.where(
        np.abs(F.ie[first]) > 1e-3, F.ie[first], 1.0
    )
    Rc = float(np.median(r))
    if "R0" in fit and Rc > 0:
        out["R0"] = Rc / (1.0 + nominal["chi_w"] * nominal["alpha_cu"] * (F.Tw0 - F.T_ref))
    return out
