"""Compiled control laws: the functions the generated kernel calls by name, once per loop and
world at each control tick (inlined: the same arithmetic as written here, in this order)."""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def pi_step(
    e: float,
    integ: float,
    acc: float,
    vel: float,
    kp: float,
    ki_ts: float,
    k_acc: float,
    k_vel: float,
    u_min: float,
    u_max: float,
) -> tuple[float, float]:
    """(command, next integrator) of the PI law of :mod:`counterfault.control.controller`.

    ``e`` is the error, ``integ`` the integrator, ``acc`` / ``vel`` the reference's second and
    first derivatives, ``ki_ts`` = ki Ts.  Anti-windup by clamping: no integration while
    saturated and pushing further out.
    """
    v = kp * e + integ + k_acc * acc + k_vel * vel
    hold = (v > u_max and e > 0.0) or (v < u_min and e < 0.0)
    ci = min(max(integ + ki_ts * e, u_min), u_max)
    return min(max(v, u_min), u_max), (integ if hold else ci)


@njit(cache=True, error_model="numpy", inline="always")
def pi_step_unclamped(
    e: float,
    integ: float,
    acc: float,
    vel: float,
    kp: float,
    ki_ts: float,
    k_acc: float,
    k_vel: float,
    u_min: float,
    u_max: float,
) -> tuple[float, float]:
    """:func:`pi_step` without anti-windup (``anti_windup = "none"``): the command is
    saturated, the integrator integrates every error, saturated or not (it winds up)."""
    v = kp * e + integ + k_acc * acc + k_vel * vel
    return min(max(v, u_min), u_max), integ + ki_ts * e


@njit(cache=True, error_model="numpy", inline="always")
def open_loop_step(command: float, u_min: float, u_max: float) -> float:
    """The open-loop command clipped to the actuator limits."""
    return min(max(command, u_min), u_max)
