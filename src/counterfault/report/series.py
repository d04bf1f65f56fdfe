"""Long trajectories made small for a web page: a min/max pyramid, int16, deflate, base64.

A trace of ``n`` samples every ``dt`` seconds becomes *segments* of evenly spaced points:

* the *levels* of a min/max pyramid: level ``k`` splits the samples into bins of
  ``floor * 4**k`` samples and keeps each bin's minimum and maximum, in the order they occur,
  at a quarter and three quarters of the bin (so the points of a level are evenly spaced by
  half a bin); ``floor`` is the bin of about :data:`FLOOR_S` seconds (1: the samples
  themselves), and the coarsest level has at most :data:`POINT_BUDGET` points.  Min/max keeps
  every peak a plot of the samples would show (LTTB can drop one);
* *windows* of the samples themselves (full rate) around given times (fault onsets, events,
  peaks), when the finest level is coarser than the samples.

Every segment is quantised to int16 over the trace's range (``y = lo + (q + 32767) *
scale``, ``q = -32768`` for a missing value), delta-coded (wrapping in int16), and all of a
trace's segments are deflated (zlib) together and base64-coded.  The page
(``report/report.js``) decodes them with ``DecompressionStream('deflate')`` and draws, for
the visible time range, the finest segment with at most :data:`POINT_BUDGET` points there.
numpy only: no plotting library decimates inside a saved page.
"""

from __future__ import annotations

import base64
import math
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

#: the most points of one trace the page draws at once (SVG stays responsive below ~4000)
POINT_BUDGET = 4000
#: the finest pyramid bin [s]
FLOOR_S = 0.064
#: bins grow by this factor from one level to the next
FACTOR = 4
#: width of a full-rate window around a marked time [s]
WINDOW_S = 10.0
#: the quantised value that stands for a missing sample
MISSING = -32768


def _quantiser(y: np.ndarray) -> tuple[float, float]:
    """(lo, scale) mapping the finite range of ``y`` onto -32767..32767."""
    finite = y[np.isfinite(y)]
    if finite.size == 0:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    scale = (hi - lo) / 65534.0 if hi > lo else 1.0
    return lo, scale


def quantise(y: np.ndarray, lo: float, scale: float) -> np.ndarray:
    """int16 codes of ``y`` (non-finite values: :data:`MISSING`)."""
    q = np.full(y.shape, MISSING, dtype=np.int16)
    ok = np.isfinite(y)
    q[ok] = (np.clip(np.rint((y[ok] - lo) / scale), 0, 65534) - 32767).astype(np.int16)
    return q


def minmax_level(y: np.ndarray, b: int) -> np.ndarray:
    """Each bin of ``b`` samples as (first, second) of its (min, max) in order of occurrence,
    flattened (``2 * ceil(n / b)`` values; a bin without a finite sample gives NaN twice)."""
    n = y.size
    nb = -(-n // b)
    pad = np.concatenate([y, np.full(nb * b - n, np.nan)]).reshape(nb, b)
    finite = np.isfinite(pad)
    lo_src = np.where(finite, pad, np.inf)
    hi_src = np.where(finite, pad, -np.inf)
    imin, imax = lo_src.argmin(axis=1), hi_src.argmax(axis=1)
    rows = np.arange(nb)
    mn, mx = lo_src[rows, imin], hi_src[rows, imax]
    empty = ~finite.any(axis=1)
    mn[empty], mx[empty] = np.nan, np.nan
    first = np.where(imin <= imax, mn, mx)
    second = np.where(imin <= imax, mx, mn)
    return np.column_stack([first, second]).ravel()


def levels(n: int, dt: float) -> list[int]:
    """Bin sizes [samples] of the pyramid of ``n`` samples every ``dt`` s (1: the samples)."""
    floor = max(1, int(round(FLOOR_S / dt)))
    if n <= POINT_BUDGET:
        return [1]
    out = [floor]
    while (2 if out[-1] > 1 else 1) * -(-n // out[-1]) > POINT_BUDGET:
        out.append(out[-1] * FACTOR)
    return out


def windows(n: int, t0: float, dt: float, marks: Sequence[float]) -> list[tuple[int, int]]:
    """Merged [start, stop) sample ranges of :data:`WINDOW_S` around each mark inside the run."""
    half = int(round(WINDOW_S / (2 * dt)))
    spans = []
    for m in sorted(marks):
        if not math.isfinite(m):
            continue
        c = int(round((m - t0) / dt))
        if -half <= c < n + half:
            spans.append((max(0, c - half), min(n, c + half)))
    merged: list[tuple[int, int]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        elif b > a:
            merged.append((a, b))
    return merged


def encode(y: np.ndarray, t0: float, dt: float, marks: Sequence[float] = ()) -> dict[str, Any]:
    """The segments of one trace (samples ``y`` at ``t0 + j * dt``) as the page reads them:
    ``{"lo", "scale", "data" (base64 of the deflated int16 deltas), "segments": [{"kind":
    "level" | "window", "bin", "x0", "dx", "n", "offset"}]}`` (``offset``, ``n`` in points)."""
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size == 0:
        raise ValueError(f"a trace must be a non-empty 1-D array, got shape {y.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite time > 0 s, got {dt!r}")
    lo, scale = _quantiser(y)
    parts, segments, offset = [], [], 0
    bins = levels(y.size, dt)
    spans = windows(y.size, t0, dt, marks) if bins[0] > 1 else []
    for a, b in spans:
        parts.append(y[a:b])
        segments.append(
            {"kind": "window", "bin": 1, "x0": t0 + a * dt, "dx": dt, "n": b - a, "offset": offset}
        )
        offset += b - a
    for b in bins:
        v = y if b == 1 else minmax_level(y, b)
        x0 = t0 if b == 1 else t0 + 0.25 * b * dt
        dx = dt if b == 1 else 0.5 * b * dt
        parts.append(v)
        segments.append(
            {"kind": "level", "bin": b, "x0": x0, "dx": dx, "n": v.size, "offset": offset}
        )
        offset += v.size
    codes = []
    for v in parts:
        q = quantise(v, lo, scale)
        d = q.copy()
        d[1:] = q[1:] - q[:-1]  # wraps in int16; the page undoes it with the same wrap
        codes.append(d)
    raw = np.concatenate(codes).astype("<i2").tobytes()
    data = base64.b64encode(zlib.compress(raw, 9)).decode("ascii")
    return {"lo": lo, "scale": scale, "missing": MISSING, "data": data, "segments": segments}
