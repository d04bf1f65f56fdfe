"""The divergence check: a run stops as soon as a world's state or an input is not finite.

The simulator calls :func:`check_block` after every block (about a second of simulated time):
one ``np.isfinite`` over the state array and the controller's two values per world, and one
over the block's exogenous inputs, which costs nothing beside the block's kernel call.  A
state that overflows to inf, or turns NaN (0/0, inf - inf), never comes back: without this
check the run would go on to the end and its scores and events would be read from NaN.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


class NonFiniteStateError(ValueError):
    """A world's state (or an exogenous input) stopped being finite; ``str()`` names the world,
    the time and the values."""

    def __init__(self, message: str, world: str | None, t: float) -> None:
        super().__init__(message)
        self.world = world
        self.t = t


def _values(names: Sequence[str], column: np.ndarray) -> str:
    return ", ".join(f"{n} = {float(v):.6g}" for n, v in zip(names, column, strict=True))


def check_block(
    worlds: Sequence[str],
    state_names: Sequence[str],
    X: np.ndarray,
    controller: Mapping[str, np.ndarray],
    span: tuple[float, float],
    records: np.ndarray | None = None,
    record_times: np.ndarray | None = None,
) -> None:
    """Raise :class:`NonFiniteStateError` if a state (rows of ``X``, one column per world; the
    first ``len(worlds)`` columns are the real worlds) or a controller value is not finite at
    the end of the block that ran over ``span`` = (from, to) [s].  The block's ``records``
    (recorded worlds x channels x samples, at ``record_times``: the first worlds, or all), if
    any, tell when it happened first."""
    n = len(worlds)
    ok = np.isfinite(X[:, :n]).all(axis=0)
    for v in controller.values():  # one value per world, or one row per loop
        fin = np.isfinite(np.asarray(v)[..., :n])
        ok &= fin.reshape(-1, n).all(axis=0) if fin.ndim > 1 else fin
    if ok.all():
        return
    c = int(np.flatnonzero(~ok)[0])
    first = None
    if records is not None and record_times is not None and records.size and c < len(records):
        bad = ~np.isfinite(records[c]).all(axis=0)
        if bad.any():
            first = float(record_times[int(np.argmax(bad))])
    t_from, t_to = span
    when = (
        f"t = {first:.6g} s (first recorded non-finite sample)"
        if first is not None
        else f"t = {t_to:.6g} s (the end of the block from {t_from:.6g} s)"
    )

    def _at(v: np.ndarray) -> str:  # one value per world, or one row per loop
        v = np.asarray(v)
        col = v[..., c]
        return f"{float(col):.6g}" if col.ndim == 0 else "/".join(f"{float(x):.6g}" for x in col)

    ctrl = ", ".join(f"{k} = {_at(v)}" for k, v in controller.items())
    others = int((~ok).sum()) - 1
    more = f" (and {others} more world{'s' if others > 1 else ''})" if others > 0 else ""
    raise NonFiniteStateError(
        f"the simulation diverged: the state of world {worlds[c]!r}{more} is not finite at"
        f" {when}: {_values(state_names, X[:, c])}; controller: {ctrl}."
        "  Look for numbers in the scenario that drive it out of range (initial state,"
        " profiles, fault magnitudes, interventions, replaced mechanisms).",
        worlds[c],
        first if first is not None else t_to,
    )


def check_inputs(
    names: Sequence[str], values: Sequence[np.ndarray], t0: float, step: float
) -> None:
    """Raise :class:`NonFiniteStateError` if an exogenous input is not finite: ``values[i]``
    (last axis: time, sample ``j`` at ``t0 + j step`` [s]) of input ``names[i]``."""
    for name, v in zip(names, values, strict=True):
        bad = ~np.isfinite(v)
        if bad.any():
            flat = int(np.flatnonzero(bad)[0])
            j = int(np.unravel_index(flat, v.shape)[-1])
            t = t0 + j * step
            raise NonFiniteStateError(
                f"the input {name!r} is not finite at t = {t:.6g} s (value {float(v.flat[flat])});"
                " its profile overflows.",
                None,
                t,
            )
