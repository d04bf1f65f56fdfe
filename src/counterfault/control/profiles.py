"""Exogenous signal profiles as composable data: references, loads, ambient, open-loop voltage.

Each profile evaluates, vectorised over a time grid, to its value and its first and second time
derivatives (the controller's feed-forward uses them).  Profiles are frozen and validate
themselves; ``Sum`` composes them.  Units are those of the signal they drive (SI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _finite(kind: str, **fields: float) -> None:
    """Every field a finite real number (not a boolean), or ValueError naming the field."""
    for name, v in fields.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise TypeError(f"{kind}: {name} must be a number, got {v!r}")
        if not math.isfinite(v):
            raise ValueError(f"{kind}: {name} must be a finite number, got {v!r}")


class Profile:
    """Base class: ``evaluate(t) -> (value, d/dt, d2/dt2)`` on an array of times [s]."""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        return self.evaluate(np.asarray(t, dtype=float))[0]

    def __add__(self, other: Profile) -> Profile:
        return Sum((self, other))


@dataclass(frozen=True)
class Constant(Profile):
    value: float = 0.0

    def __post_init__(self) -> None:
        _finite("Constant", value=self.value)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(t)
        return z + self.value, z, z.copy()


@dataclass(frozen=True)
class Step(Profile):
    """``before`` until ``time``, ``after`` from then on."""

    time: float
    after: float
    before: float = 0.0

    def __post_init__(self) -> None:
        _finite("Step", time=self.time, after=self.after, before=self.before)
        if not self.time >= 0:
            raise ValueError(f"Step: time must be >= 0 s, got {self.time!r}")

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(t)
        return np.where(t >= self.time, self.after, self.before) + z, z, z.copy()


@dataclass(frozen=True)
class Ramp(Profile):
    """``offset + slope * (t - start)`` from ``start`` (``offset`` before)."""

    slope: float
    start: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        _finite("Ramp", slope=self.slope, start=self.start, offset=self.offset)
        if not self.start >= 0:
            raise ValueError(f"Ramp: start must be >= 0 s, got {self.start!r}")

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        on = t >= self.start
        v = self.offset + np.where(on, self.slope * (t - self.start), 0.0)
        return v, np.where(on, self.slope, 0.0), np.zeros_like(t)


@dataclass(frozen=True)
class Sine(Profile):
    """``offset + amplitude * sin(2 pi frequency t + phase)``."""

    amplitude: float
    frequency: float
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        _finite(
            "Sine",
            amplitude=self.amplitude,
            frequency=self.frequency,
            phase=self.phase,
            offset=self.offset,
        )
        if not self.frequency > 0:
            raise ValueError(f"Sine: frequency must be > 0 Hz, got {self.frequency!r}")

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2.0 * math.pi * self.frequency
        arg = w * t + self.phase
        return (
            self.offset + self.amplitude * np.sin(arg),
            self.amplitude * w * np.cos(arg),
            -self.amplitude * w * w * np.sin(arg),
        )


@dataclass(frozen=True)
class PiecewiseLinear(Profile):
    """Linear between knots ``(times[i], values[i])``; held outside; repeats if ``period``.

    A knot time may repeat to make a jump (a step).  Moves, reversals and dwell phases are
    written as knots.  With ``period`` the pattern on [0, period) repeats for ever.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]
    period: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", tuple(float(x) for x in self.times))
        object.__setattr__(self, "values", tuple(float(x) for x in self.values))
        if len(self.times) != len(self.values) or len(self.times) < 1:
            raise ValueError("PiecewiseLinear: times and values need the same, non-zero length")
        for i, (t, v) in enumerate(zip(self.times, self.values, strict=True)):
            _finite("PiecewiseLinear", **{f"times[{i}]": t, f"values[{i}]": v})
        if self.period is not None:
            _finite("PiecewiseLinear", period=self.period)
        if any(b < a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError(f"PiecewiseLinear: times must not decrease, got {self.times}")
        if self.times[0] < 0:
            raise ValueError("PiecewiseLinear: times must be >= 0 s")
        if self.period is not None and not self.period >= self.times[-1]:
            raise ValueError(
                f"PiecewiseLinear: period ({self.period!r} s) must cover the last knot"
                f" ({self.times[-1]!r} s)"
            )

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tt = np.mod(t, self.period) if self.period else t
        xs = np.asarray(self.times)
        ys = np.asarray(self.values)
        # right-continuous at jumps: take the last knot with time <= t
        i = np.clip(np.searchsorted(xs, tt, side="right") - 1, 0, len(xs) - 1)
        j = np.minimum(i + 1, len(xs) - 1)
        span = xs[j] - xs[i]
        slope = np.where(span > 0, (ys[j] - ys[i]) / np.where(span > 0, span, 1.0), 0.0)
        v = ys[i] + slope * (tt - xs[i])
        before = tt < xs[0]
        v = np.where(before, ys[0], v)
        slope = np.where(before | (tt >= xs[-1]), 0.0, slope)
        return v, slope, np.zeros_like(t)


@dataclass(frozen=True, eq=False)
class Held(Profile):
    """A recorded signal held from each sample to the next (zero-order hold): ``values[j]``
    from ``times[j]`` on, the first value before the first sample.

    For replaying a log's recorded actuator commands (what the controller put out, held over
    each control period) into a plant driven open loop.  ``times`` strictly increasing and
    finite, ``values`` finite; both kept as read-only float64 copies.  Derivatives are 0.
    """

    times: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        t = np.array(self.times, dtype=np.float64)
        v = np.array(self.values, dtype=np.float64)
        if t.ndim != 1 or v.shape != t.shape or t.size == 0:
            raise ValueError(
                f"Held: times and values need the same, non-zero length, got {t.shape} and"
                f" {v.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("Held: times and values must be finite")
        gaps = np.diff(t)
        if np.any(gaps <= 0):
            raise ValueError("Held: times must be strictly increasing")
        t.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        # the sample at or before each time (a float time a hair below its sample instant,
        # k * dt rounded, still takes that sample: 1e-9 of the spacing is far above rounding);
        # taken once (the engine evaluates a profile once per block); the spacing of evenly
        # spaced samples is their mean, of others the median (~30 ms over a 1.2e6-sample log)
        # evenly spaced samples (a log at its rate): the index by arithmetic, not a search
        # (within 5e-10 of a spacing, half the tolerance: a time near a sample instant, as a
        # step's is, takes the same sample either way; the times of a 1200 s log at 1 kHz
        # are off their grid by 2.3e-10 of a spacing, float rounding at 1200 s)
        even, step = False, 1.0
        if t.size > 1:
            step = (t[-1] - t[0]) / (t.size - 1)
            even = bool(np.all(np.abs(t - (t[0] + step * np.arange(t.size))) <= 5e-10 * step))
            if not even:
                step = float(np.median(gaps))
        object.__setattr__(self, "_tol", 1e-9 * step)
        object.__setattr__(self, "_step", step if even else 0.0)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tol, step = self._tol, self._step  # type: ignore[attr-defined]
        if step:
            i = np.floor((t + tol - self.times[0]) / step).astype(np.int64)
        else:
            i = np.searchsorted(self.times, t + tol, side="right") - 1
        i = np.clip(i, 0, self.times.size - 1)
        z = np.zeros_like(t)
        return self.values[i], z, z.copy()


@dataclass(frozen=True)
class Sum(Profile):
    terms: tuple[Profile, ...]

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = [np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)]
        for p in self.terms:
            for k, a in enumerate(p.evaluate(t)):
                out[k] = out[k] + a
        return out[0], out[1], out[2]
