"""The dt check: RK4 is refused where a linearisation of the plant is outside its stability region.

At the plant's probe states (for the motor: omega = 0, where the tanh of eq. 4 is steepest,
cold and hot winding) the Jacobian of the right-hand side is taken by central differences of the
independent libm-based right-hand side; every eigenvalue lambda must satisfy
|R(lambda dt)| <= 1 with R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (classic RK4).  On the negative
real axis this is |lambda| dt <= 2.785.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from counterfault.scm.model import Plant

RK4_REAL_LIMIT = 2.785293563405282


class StabilityError(ValueError):
    """dt is beyond RK4's stability bound for some world."""


@dataclass(frozen=True)
class StiffMode:
    eigenvalue: complex
    dt_max: float
    state: str  # the state the mode is mostly made of


def rk4_amplification(z: complex) -> float:
    """|R(z)|, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: classic RK4's stability function."""
    return abs(1 + z + z * z / 2 + z**3 / 6 + z**4 / 24)


def dt_limit(lam: complex) -> float:
    """Largest dt with |R(lam dt)| <= 1 (bisection along the ray; inf for Re(lam) >= 0)."""
    if lam.real >= 0:
        return float("inf")
    if abs(lam.imag) <= 1e-12 * abs(lam.real):
        return RK4_REAL_LIMIT / abs(lam.real)
    lo, hi = 0.0, 10.0 / abs(lam)
    for _ in range(60):  # plain complex arithmetic: ~1 us a step
        mid = 0.5 * (lo + hi)
        if rk4_amplification(lam * mid) <= 1.0 + 1e-12:
            lo = mid
        else:
            hi = mid
    return lo


def jacobian(
    rhs: Callable[..., list[float]],
    x: np.ndarray,
    params: Mapping[str, float],
    faults: Mapping[str, float],
    inputs: Mapping[str, float],
) -> np.ndarray:
    n = len(x)
    jac = np.empty((n, n))
    for j in range(n):
        h = 1e-7 * max(1.0, abs(x[j]))
        xp = x.copy()
        xm = x.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (
            np.asarray(rhs(xp, params, faults, inputs))
            - np.asarray(rhs(xm, params, faults, inputs))
        ) / (2 * h)
    return jac


def stiff_modes(
    plant: Plant,
    rhs: Callable[..., list[float]],
    params: Mapping[str, float],
    faults: Mapping[str, float],
    inputs: Mapping[str, float],
) -> list[StiffMode]:
    """Eigen-modes at every probe state, stiffest first."""
    modes: list[StiffMode] = []
    for probe in plant.stiff_probes(params, inputs):
        x = np.array([probe[s] for s in plant.state_names], dtype=float)
        lam, vec = np.linalg.eig(jacobian(rhs, x, params, faults, inputs))
        for k in range(len(lam)):
            state = plant.state_names[int(np.argmax(np.abs(vec[:, k])))]
            modes.append(StiffMode(complex(lam[k]), dt_limit(complex(lam[k])), state))
    modes.sort(key=lambda m: m.dt_max)
    return modes


_MODES: dict[tuple, StiffMode] = {}


def _stiffest(plant, rhs, params, faults, inputs) -> StiffMode:
    key = (
        plant.name,
        plant.state_names,
        tuple(sorted(params.items())),
        tuple(sorted(faults.items())),
        tuple(sorted(inputs.items())),
    )
    if key not in _MODES:
        if len(_MODES) > 4096:
            _MODES.clear()
        _MODES[key] = stiff_modes(plant, rhs, params, faults, inputs)[0]
    return _MODES[key]


def check_dt(
    plant: Plant,
    rhs: Callable[..., list[float]],
    dt: float,
    world: str,
    params: Mapping[str, float],
    faults: Mapping[str, float],
    inputs: Mapping[str, float],
) -> StiffMode:
    """The stiffest mode; raise :class:`StabilityError` if dt exceeds its bound."""
    mode = _stiffest(plant, rhs, params, faults, inputs)
    if dt > mode.dt_max:
        hint = ""
        if mode.state == "omega" and "eps" in params:
            hint = (
                " This is the friction mode: its slope (tau_C + dtau_C + tau_S)/(eps*J) grows as"
                f" eps = {params['eps']:g} rad/s shrinks; raise eps or lower dt."
            )
        raise StabilityError(
            f"dt = {dt:g} s is beyond the RK4 stability bound in world {world!r}: the"
            f" eigenvalue {mode.eigenvalue.real:.4g}{mode.eigenvalue.imag:+.4g}j 1/s"
            f" (mostly {mode.state}) needs dt <= {mode.dt_max:.4g} s.{hint}"
            " To run anyway: allow_unstable=True (scenario: [simulation] allow_unstable = true;"
            " counterfault simulate --allow-unstable)."
        )
    return mode
