"""Baseline: the closed-loop motor simulation written the way a typical user would.

A plain-Python right-hand side of the 5-state maxon RE 40 model (the same equations and the
same default parameters as ``counterfault.plants.dc_motor``, faults absent), a discrete PI
position loop at 1 kHz on the noisy, quantised (2 pi / 1024) measured angle, saturated at
+-24 V, and ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9) called once per 1 ms
control tick with the voltage held over the tick.

    L dI/dt      = u - R(T_w) i - k w
    J dw/dt      = k i - tau_f(w) - M_L
    dtheta/dt    = w
    C_w dT_w/dt  = i^2 R(T_w) - (T_w - T_h) / R_wh
    C_h dT_h/dt  = eta_h k_r w^2 + (T_w - T_h) / R_wh - (T_h - T_a) / R_ha
    R(T_w)       = R0 (1 + alpha_cu (T_w - T_ref))
    tau_f(w)     = (tau_C + tau_S exp(-(w / omega_C)^2)) tanh(w / eps) + k_r w

The controller is the engine's ``PIController()``: kp = 6 V/rad, ki = 60 V/(rad s), inertia
feed-forward R0 J / k times the reference acceleration, clamping anti-windup.  The reference
(``REFERENCE_AMPLITUDE``, ``REFERENCE_FREQUENCY``) and load (``LOAD``) are the ones
``benchmarks/engine.py`` gives the compiled engine, so both simulate the same experiment.

``run_baseline(duration)`` returns ``(wall_seconds, n_equivalent_steps)`` where
``n_equivalent_steps = duration / 1e-4`` is the number of RK4 steps the compiled engine takes
for the same simulated time, so ``wall / n_equivalent_steps`` is directly comparable with the
engine's ns per step.

Run on its own: ``python benchmarks/baseline_scipy.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from counterfault.plants import dc_motor

#: The experiment shared with benchmarks/engine.py.
REFERENCE_AMPLITUDE = 2.0  # rad
REFERENCE_FREQUENCY = 0.5  # Hz
LOAD = 0.05  # N m
AMBIENT = 25.0 + 273.15  # K
ENGINE_DT = 1e-4  # s, the compiled engine's RK4 step (for the equivalent step count)

# the controller and sensor settings of the engine's defaults
TS = 1e-3  # s, control period (1 kHz angle sensor)
KP = 6.0
KI = 60.0
U_MAX = 24.0
ENCODER_QUANTUM = 2.0 * math.pi / 1024.0
THETA_SIGMA = 0.002  # rad


def motor_rhs(params: dict[str, float]):
    """``rhs(t, x, u, M_L, T_a)`` of the motor, closed over the parameter values."""
    R0 = params["R0"]
    L = params["L"]
    k = params["k"]
    J = params["J"]
    alpha = params["alpha_cu"]
    T_ref = params["T_ref"]
    tau_C = params["tau_C"]
    k_r = params["k_r"]
    tau_S = params["tau_S"]
    omega_C = params["omega_C"]
    eps = params["eps"]
    R_wh = params["R_wh"]
    R_ha = params["R_ha"]
    C_w = params["C_w"]
    C_h = params["C_h"]
    eta_h = params["eta_h"]

    def rhs(t, x, u, M_L, T_a):
        i, w, theta, T_w, T_h = x
        R = R0 * (1.0 + alpha * (T_w - T_ref))
        tau_f = (tau_C + tau_S * math.exp(-((w / omega_C) ** 2))) * math.tanh(w / eps) + k_r * w
        di = (u - R * i - k * w) / L
        dw = (k * i - tau_f - M_L) / J
        dtheta = w
        dT_w = (i * i * R - (T_w - T_h) / R_wh) / C_w
        dT_h = (eta_h * k_r * w * w + (T_w - T_h) / R_wh - (T_h - T_a) / R_ha) / C_h
        return [di, dw, dtheta, dT_w, dT_h]

    return rhs


def simulate_baseline(
    duration: float = 10.0, seed: int = 0, rtol: float = 1e-6, atol: float = 1e-9
) -> dict[str, float]:
    """Run the closed loop for ``duration`` seconds; timings and a few result figures."""
    # imported here, not at the top, so that importing this module for its constants (the
    # memory measurement of benchmarks/engine.py does) does not load SciPy (~35 MB RSS)
    from scipy.integrate import solve_ivp

    params = dc_motor().defaults()
    rhs = motor_rhs(params)
    kff_acc = params["R0"] * params["J"] / params["k"]
    rng = np.random.default_rng(seed)
    w_ref = 2.0 * math.pi * REFERENCE_FREQUENCY

    x = np.array([0.0, 0.0, 0.0, AMBIENT, AMBIENT])
    integ = 0.0
    n_ticks = int(round(duration / TS))
    nfev = 0
    sq_err = 0.0
    t0 = time.perf_counter()
    for k in range(n_ticks):
        t = k * TS
        # measure (quantise, then add noise), as the engine's angle sensor does
        theta_meas = ENCODER_QUANTUM * math.floor(x[2] / ENCODER_QUANTUM)
        theta_meas += THETA_SIGMA * rng.standard_normal()
        ref = REFERENCE_AMPLITUDE * math.sin(w_ref * t)
        acc_ref = -REFERENCE_AMPLITUDE * w_ref * w_ref * math.sin(w_ref * t)
        e = ref - theta_meas
        sq_err += e * e
        v = KP * e + integ + kff_acc * acc_ref
        u = min(max(v, -U_MAX), U_MAX)
        if not ((v > U_MAX and e > 0.0) or (v < -U_MAX and e < 0.0)):
            integ = min(max(integ + KI * TS * e, -U_MAX), U_MAX)
        sol = solve_ivp(
            rhs, (t, t + TS), x, method="RK45", rtol=rtol, atol=atol, args=(u, LOAD, AMBIENT)
        )
        if not sol.success:  # pragma: no cover
            raise RuntimeError(f"solve_ivp failed at t = {t:g} s: {sol.message}")
        x = sol.y[:, -1]
        nfev += sol.nfev
    wall = time.perf_counter() - t0
    return {
        "wall_s": wall,
        "simulated_s": n_ticks * TS,
        "n_equivalent_steps": int(round(n_ticks * TS / ENGINE_DT)),
        "solve_ivp_calls": n_ticks,
        "rhs_evaluations": nfev,
        "rms_tracking_error_rad": math.sqrt(sq_err / max(1, n_ticks)),
        "final_theta_rad": float(x[2]),
        "final_T_w_K": float(x[3]),
    }


def run_baseline(duration: float = 10.0) -> tuple[float, int]:
    """``(wall_seconds, n_equivalent_steps)`` of the closed loop over ``duration`` seconds."""
    r = simulate_baseline(duration)
    return r["wall_s"], r["n_equivalent_steps"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (10)")
    args = ap.parse_args()
    r = simulate_baseline(args.seconds)
    r["ns_per_equivalent_step"] = r["wall_s"] / r["n_equivalent_steps"] * 1e9
    print(json.dumps(r, indent=2))


if __name__ == "__main__":
    main()
