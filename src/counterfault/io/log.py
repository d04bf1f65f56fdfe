"""Reading measured logs: CSV and Parquet tables, adapted by a TOML column/unit map.

Without a map, a file is read as the trajectory ``counterfault simulate`` writes: time ``t``
[s], the measurements ``<sensor>_meas`` (each sample once, at its instant: the trajectory holds
a measurement until the next sample), the known inputs, each actuator's command (the
controller's output, as a real controller logs it) and ``ref`` (``ref_<sensor>`` per loop of a
plant with several).  Its true-state columns (``i_a``, ``T_w``, ...) are never used: not
converted, not checked, not kept (a Parquet reader does not even load them).

A :class:`ColumnMap` (TOML, see ``examples/columns-example.toml``) adapts a foreign log: the
time column and its unit, and per channel and input the source column, its unit, and an
optional scale and offset (``value_in_unit = scale * raw + offset``, then converted to SI).
Every other column of the file must be listed under ``ignore``.  In a wide table, where slower
channels are empty between their samples, each channel's time base is the rows where it has a
value (an empty CSV cell or a Parquet null: no sample; a ``nan`` or ``inf`` is a bad value).

Everything that makes a log unusable raises :class:`~counterfault.abduction.log.LogError`
naming the file, the column and the data row (1-based; in a CSV, data row r is line r + 1).
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from counterfault.abduction.log import REF, Channel, Log, LogError, held_samples
from counterfault.scm.model import Plant
from counterfault.units import ZERO_C


# -- units ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Unit:
    """SI value = raw * mul / div + add (only the operations that are not the identity, so a
    unit in thousandths converts by one correctly rounded division)."""

    si: str
    mul: float = 1.0
    div: float = 1.0
    add: float = 0.0

    @property
    def factor(self) -> float:
        return self.mul / self.div

    def to_si(self, x: np.ndarray) -> np.ndarray:
        if self.mul != 1.0:
            x = x * self.mul
        if self.div != 1.0:
            x = x / self.div
        if self.add != 0.0:
            x = x + self.add
        return x


#: Units a column map may name, with the SI unit each converts to.
UNITS: Mapping[str, _Unit] = {
    "s": _Unit("s"),
    "ms": _Unit("s", div=1e3),
    "us": _Unit("s", div=1e6),
    "V": _Unit("V"),
    "mV": _Unit("V", div=1e3),
    "A": _Unit("A"),
    "mA": _Unit("A", div=1e3),
    "rad": _Unit("rad"),
    "deg": _Unit("rad", mul=math.pi / 180.0),
    "rad/s": _Unit("rad/s"),
    "rpm": _Unit("rad/s", mul=math.pi / 30.0),
    "deg/s": _Unit("rad/s", mul=math.pi / 180.0),
    "K": _Unit("K"),
    "degC": _Unit("K", add=ZERO_C),
    "N*m": _Unit("N*m"),
    "mN*m": _Unit("N*m", div=1e3),
}

#: Plausible SI values by unit: far outside what the motors modelled here reach (the RE 40,
#: shared/guide/MOTOR.md: 24 V, 80.2 A starting current, 2.42 N m stall torque, 794 rad/s
#: no-load speed, 155 degC winding limit), so a value outside is a unit slip, not a motor: mV,
#: mA or mN m read as V, A or N m at the nominal point (6 A, 0.177 N m); degC read as kelvin.
PLAUSIBLE: Mapping[str, tuple[float, float]] = {
    "K": (173.15, 773.15),  # -100 degC to 500 degC
    "V": (-1000.0, 1000.0),
    "A": (-1000.0, 1000.0),
    "N*m": (-100.0, 100.0),
    "rad/s": (-1.0e4, 1.0e4),  # 95 000 rpm
}

#: Two signals whose ratio decides a unit slip must each move at least this much [their unit].
_MIN_MOTION = 2.0
#: A ratio within this relative distance of a unit-slip ratio is that slip.
_RATIO_TOL = 0.1
#: ... provided the two are that linearly related (coefficient of determination).
_MIN_R2 = 0.9
#: ... judged on about this many samples, evenly spread (a ratio needs no more).
_FIT_POINTS = 20_000

_UnitName = Literal[
    "s", "ms", "us", "V", "mV", "A", "mA", "rad", "deg", "rad/s", "rpm", "deg/s", "K", "degC",
    "N*m", "mN*m",
]  # fmt: skip


# -- the column map -------------------------------------------------------------------------
class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TimeColumn(_Model):
    """The time column: seconds = to_s(scale * raw + offset)."""

    column: str = Field(min_length=1, description="source column")
    unit: Literal["s", "ms", "us"] = "s"
    scale: float = Field(1.0, allow_inf_nan=False)
    offset: float = Field(0.0, allow_inf_nan=False, description="in the column's unit")


class ColumnSpec(_Model):
    """Where a channel or input comes from: SI = to_si(scale * raw + offset, unit)."""

    column: str = Field(min_length=1, description="source column")
    unit: _UnitName | None = Field(None, description="the column's unit; default: the SI unit")
    scale: float = Field(1.0, allow_inf_nan=False)
    offset: float = Field(0.0, allow_inf_nan=False, description="in the column's unit")


class ColumnMap(_Model):
    """A column/unit map for a foreign log (TOML: ``[time]``, ``[channels.NAME]``,
    ``[inputs.NAME]``, ``ignore = [...]``, ``delimiter``)."""

    time: TimeColumn
    channels: dict[str, ColumnSpec] = Field(min_length=1, description="by sensor name")
    inputs: dict[str, ColumnSpec] = Field(default_factory=dict, description="by input name")
    ignore: list[str] = Field(default_factory=list, description="columns not used")
    delimiter: str = Field(",", min_length=1, max_length=1, description="CSV field separator")


def _format(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            from counterfault.io.fields import unknown_field

            msg = unknown_field(ColumnMap, tuple(err["loc"]))
        given = err.get("input")
        shown = "" if isinstance(given, dict) else f" (got {given!r})"
        lines.append(f"{loc}: {msg}{shown}")
    return "\n".join(lines)


def parse_column_map(data: Mapping[str, Any], source: str = "<column map>") -> ColumnMap:
    """Validate a column-map mapping; raise :class:`LogError` listing every problem."""
    try:
        return ColumnMap.model_validate(dict(data))
    except ValidationError as exc:
        raise LogError(f"{source}: invalid column map\n{_format(exc)}") from None


def load_column_map(path: str | Path) -> ColumnMap:
    """Read and validate a TOML column map."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{p}: no such column map file") from None
    except IsADirectoryError:
        raise LogError(f"{p}: is a directory, not a column map file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{p}: cannot read the column map: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LogError(f"{p}: not valid TOML: {exc}") from None
    return parse_column_map(data, str(p))


# -- the table ------------------------------------------------------------------------------
_PANDAS_INDEX = "__index_level_"


@dataclass(frozen=True)
class _Entry:
    kind: Literal["channel", "input"]
    name: str
    column: str
    unit: str  # the column's unit
    si: str  # the plant's SI unit
    scale: float = 1.0
    offset: float = 0.0


@dataclass
class _Table:
    path: Path
    csv: bool
    names: list[str]

    def where(self, column: str, row: int) -> str:
        """``row`` is 1-based among the data rows."""
        line = f" (line {row + 1})" if self.csv else ""
        return f"column {column!r}, data row {row}{line}"

    def fail(self, msg: str) -> LogError:
        return LogError(f"{self.path}: {msg}")


def _open(path: Path, delimiter: str) -> _Table:
    suffix = path.suffix.lower()
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a directory, not a log file")
    if suffix not in (".csv", ".tsv", ".parquet", ".pq"):
        raise LogError(
            f"{path}: unknown log format {path.suffix or '(no suffix)'!r};"
            " a log is CSV (.csv, .tsv) or Parquet (.parquet, .pq)"
        )
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise LogError(f"{path}: cannot read the file: {exc}") from None
    if not head:
        raise LogError(f"{path}: the file is empty")
    if suffix in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        try:
            schema = pq.read_schema(path)
        except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... for non-Parquet
            raise LogError(f"{path}: not a Parquet table: {exc}") from None
        names = list(schema.names)
        return _Table(path, False, names)
    if head.startswith(b"PAR1"):
        raise LogError(f"{path}: is a Parquet file, not CSV: name it .parquet")
    if b"\x00" in head:
        raise LogError(f"{path}: a binary file, not a CSV table")
    sep = "\t" if suffix == ".tsv" and delimiter == "," else delimiter
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            header = next(csv.reader(f, delimiter=sep, skipinitialspace=True), [])
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: not a CSV text table: {exc}") from None
    names = list(header)
    if not any(n.strip() for n in names):
        raise LogError(f"{path}: the first line is empty: a CSV log starts with a header line")
    return _Table(path, True, names)


def _read(table: _Table, columns: list[str], delimiter: str) -> tuple[int, dict[str, Any]]:
    """Read ``columns``: (number of data rows, {name: float64 values or str array})."""
    if not table.csv:
        import pyarrow.parquet as pq

        try:
            tab = pq.read_table(table.path, columns=columns)
        except Exception as exc:
            raise table.fail(f"not a Parquet table: {exc}") from None
        return tab.num_rows, {c: tab.column(c) for c in columns}
    import pandas as pd

    sep = "\t" if table.path.suffix.lower() == ".tsv" and delimiter == "," else delimiter
    try:
        df = pd.read_csv(
            table.path,
            sep=sep,  # every column, so that the parser refuses a row with too many fields
            na_filter=False,
            skip_blank_lines=False,
            encoding="utf-8-sig",
            low_memory=False,
            skipinitialspace=True,
        )
    except (pd.errors.ParserError, ValueError, UnicodeDecodeError) as exc:
        raise table.fail(f"not a CSV table: {exc}") from None
    return len(df), {c: df[c] for c in columns}


def _numbers(table: _Table, column: str, data: Any) -> tuple[np.ndarray, np.ndarray]:
    """(values, present): an empty CSV cell or a Parquet null is no sample."""
    if not table.csv:
        import pyarrow as pa
        import pyarrow.compute as pc

        typ = data.type
        if not (pa.types.is_integer(typ) or pa.types.is_floating(typ)):
            if pa.types.is_null(typ):
                return np.zeros(len(data)), np.zeros(len(data), dtype=bool)
            raise table.fail(f"column {column!r} holds {typ} values, not numbers")
        data = data.cast(pa.float64())
        if data.null_count == 0:
            return np.asarray(data.to_numpy(), dtype=np.float64), np.ones(len(data), dtype=bool)
        present = ~np.asarray(data.is_null(), dtype=bool)
        return np.asarray(pc.fill_null(data, 0.0).to_numpy(), dtype=np.float64), present
    if data.dtype.kind in "iuf":
        values = data.to_numpy(dtype=np.float64)
        return values, np.ones(len(values), dtype=bool)
    text = np.char.strip(data.to_numpy(dtype=str))
    present = text != ""
    values = np.zeros(len(text))
    try:
        values[present] = text[present].astype(np.float64)
    except ValueError:
        for j in np.flatnonzero(present):
            try:
                float(text[j])
            except ValueError:
                raise table.fail(
                    f"{table.where(column, int(j) + 1)}: {str(text[j])!r} is not a number"
                ) from None
        raise  # pragma: no cover - numpy and float() disagree on a spelling
    return values, present


# -- what to read ---------------------------------------------------------------------------
def _trajectory_plan(table: _Table, plant: Plant) -> tuple[TimeColumn, list[_Entry]]:
    names = set(table.names)
    entries = [_Entry("channel", s.name, f"{s.name}_meas", s.unit, s.unit) for s in plant.sensors]
    problems = []
    missing = [c for c in ["t"] + [e.column for e in entries] if c not in names]
    if missing:
        problems.append(f"missing required column(s) {missing}")
    for u in plant.inputs:  # known inputs, and each actuator's command (the controller's)
        if u.name in names:
            entries.append(_Entry("input", u.name, u.name, u.unit, u.unit))
    ref_unit = plant.sensor(plant.controlled).unit
    if REF in names:
        entries.append(_Entry("input", REF, REF, ref_unit, ref_unit))
    if len(plant.loops) > 1:  # a plant of several loops: each loop's reference too
        for lp in plant.loops:
            col = f"{REF}_{lp.sensor}"
            if col in names:
                unit = plant.sensor(lp.sensor).unit
                entries.append(_Entry("input", col, col, unit, unit))
    true = set(plant.state_names) | set(plant.algebraic_names)
    used = {"t"} | {e.column for e in entries}
    unknown = [
        c
        for c in table.names
        if c not in used and c not in true and not c.startswith(_PANDAS_INDEX)
    ]
    if unknown:
        problems.append(
            f"unknown column(s) {unknown}: not in the trajectory `counterfault simulate` writes"
            f" for {plant.name} (t, {', '.join(e.column for e in entries if e.kind == 'channel')},"
            f" known inputs, ref, true states); a foreign log needs a column map (--columns)"
        )
    if problems:
        raise table.fail("\n".join(problems))
    return TimeColumn(column="t"), [e for e in entries if e.column in names]


def _mapped_plan(table: _Table, plant: Plant, cmap: ColumnMap) -> tuple[TimeColumn, list[_Entry]]:
    sensors = {s.name: s.unit for s in plant.sensors}
    known = {u.name: u.unit for u in plant.inputs}
    known[REF] = sensors[plant.controlled]
    if len(plant.loops) > 1:
        for lp in plant.loops:
            known[f"{REF}_{lp.sensor}"] = sensors[lp.sensor]
    problems = []
    entries = []
    for kind, specs, allowed in (
        ("channel", cmap.channels, sensors),
        ("input", cmap.inputs, known),
    ):
        field = "channels" if kind == "channel" else "inputs"
        for name, spec in specs.items():
            if name not in allowed:
                what = "a sensor" if kind == "channel" else "an input"
                problems.append(
                    f"{field}.{name}: not {what} of {plant.name}; allowed: {list(allowed)}"
                )
                continue
            si = allowed[name]
            unit = spec.unit or si
            if UNITS[unit].si != si:
                ok = [u for u, d in UNITS.items() if d.si == si] or [si]
                problems.append(
                    f"{field}.{name}.unit = {unit!r} is not a unit of {si!r}; allowed: {ok}"
                )
                continue
            entries.append(_Entry(kind, name, spec.column, unit, si, spec.scale, spec.offset))
    have = set(table.names)
    named = [("time.column", cmap.time.column)]
    named += [(f"channels.{n}.column", s.column) for n, s in cmap.channels.items()]
    named += [(f"inputs.{n}.column", s.column) for n, s in cmap.inputs.items()]
    named += [(f"ignore[{j}]", c) for j, c in enumerate(cmap.ignore)]
    for where, col in named:
        if col not in have:
            problems.append(f"{where} names column {col!r}, which the file lacks")
    if any(col not in have for _, col in named):
        problems.append(f"the file's columns: {table.names}")
    accounted = {c for _, c in named}
    unknown = [c for c in table.names if c not in accounted and not c.startswith(_PANDAS_INDEX)]
    if unknown:
        problems.append(
            f"unknown column(s) {unknown}: not in the column map; map them or list them in"
            " ignore = [...]"
        )
    if problems:
        raise table.fail("column map does not fit the file:\n- " + "\n- ".join(problems))
    return cmap.time, entries


# -- plausibility ---------------------------------------------------------------------------
def _alternatives(unit: str) -> list[str]:
    si = UNITS[unit].si if unit in UNITS else unit
    return [u for u, d in UNITS.items() if d.si == si and u != unit]


def _check_range(table: _Table, e: _Entry, raw: np.ndarray, si: np.ndarray, rows: np.ndarray):
    if e.si not in PLAUSIBLE:
        return
    lo, hi = PLAUSIBLE[e.si]
    bad = np.flatnonzero((si < lo) | (si > hi))
    if not bad.size:
        return
    j = int(bad[0])
    hint = ""
    for alt in _alternatives(e.unit):
        v = UNITS[alt].to_si(raw)
        if np.all((v >= lo) & (v <= hi)):
            hint = f"; it looks like {alt}: set unit = {alt!r} in the column map"
            break
    what = f"{e.kind} {e.name}"
    raise table.fail(
        f"{table.where(e.column, int(rows[j]) + 1)} ({what}): {si[j]:.6g} {e.si} is not"
        f" plausible (allowed {lo:g} to {hi:g} {e.si}){hint}"
    )


def _fit(dx: np.ndarray, dy: np.ndarray) -> tuple[float, float, float, float] | None:
    """Least-squares r in dy = r dx: (r, R^2, motion of dx, motion of dy), or None."""
    den = float(dx @ dx)
    if len(dx) < 2 or den == 0.0:
        return None
    r = float(dx @ dy) / den
    res = dy - r * dx
    tot = float((dy - dy.mean()) @ (dy - dy.mean()))
    r2 = 1.0 - float(res @ res) / tot if tot > 0 else 0.0
    return r, r2, float(np.ptp(dx)), float(np.ptp(dy))


def _slip(ratio: float, x: _Entry, y: _Entry, vary_x: bool) -> tuple[str, str] | None:
    """Which unit slip turns the plant's ratio 1 of ``y`` to ``x`` into ``ratio``: (what it
    looks like, what to set) or None.  A column truly in unit v but declared in unit w reads
    f_w / f_v times its SI value, so the ratio reads (f_wy / f_vy) / (f_wx / f_vx)."""
    if abs(ratio - 1.0) <= _RATIO_TOL:
        return None
    ux, uy = UNITS.get(x.unit), UNITS.get(y.unit)
    if ux is None or uy is None or ux.add or uy.add:
        return None
    for vy in [y.unit] + _alternatives(y.unit):
        for vx in [x.unit] + (_alternatives(x.unit) if vary_x else []):
            if (vx, vy) == (x.unit, y.unit) or UNITS[vx].add or UNITS[vy].add:
                continue
            r = (uy.factor / UNITS[vy].factor) / (ux.factor / UNITS[vx].factor)
            if abs(ratio / r - 1.0) <= _RATIO_TOL and abs(r - 1.0) > _RATIO_TOL:
                fix = [(e, v) for e, v in ((y, vy), (x, vx)) if v != e.unit]
                looks = " and ".join(f"{e.kind} {e.name} is in {v}" for e, v in fix)
                sets = "; ".join(f"set unit = {v!r} for {e.name}" for e, v in fix)
                return looks, sets
    return None


def _check_kinematics(table: _Table, plant: Plant, got: Mapping[str, tuple]) -> None:
    """A sensor of a state whose derivative is another sensed state (theta' = omega) must
    agree with it; so must the reference with the controlled sensor it is the set point of."""
    by_signal = {s.signal: s.name for s in plant.sensors}
    states = {s.name: s for s in plant.states}
    pairs = []  # (integrated entry, entry, how)
    for s in plant.sensors:
        st = states.get(s.signal)
        if st is None:
            continue
        src = st.derivative.source.strip()
        if src in by_signal and by_signal[src] != s.name:
            pairs.append((("channel", by_signal[src]), ("channel", s.name), "derivative"))
    pairs.append((("channel", plant.controlled), ("input", REF), "reference"))
    for xa, ya, how in pairs:
        if xa not in got or ya not in got:
            continue
        ex, xt, xv, _ = got[xa]
        ey, yt, yv, yrows = got[ya]
        sel = np.flatnonzero((yt >= xt[0]) & (yt <= xt[-1]))  # samples of y inside x's span
        if len(sel) < 2 or len(xt) < 2:
            continue
        sel = sel[:: max(1, len(sel) // _FIT_POINTS)]
        if how == "derivative":  # y - y0 = r (X - X0), X the running integral of x
            X = np.concatenate(([0.0], np.cumsum(0.5 * (xv[1:] + xv[:-1]) * np.diff(xt))))
            xi = np.interp(yt[sel], xt, X)
            res = _fit(xi - xi[0], yv[sel] - yv[sel][0])
        else:  # the reference: y = r x + c
            xi = np.interp(yt[sel], xt, xv)
            res = _fit(xi - xi.mean(), yv[sel] - yv[sel].mean())
        # judge only a clear linear relation over enough motion (a wrapped angle is none)
        if res is None:
            continue
        r, r2, mx, my = res
        if min(mx, my) < _MIN_MOTION or r2 < _MIN_R2:
            continue
        slip = _slip(r, ex, ey, vary_x=how == "derivative")
        if slip is None:
            continue
        looks, sets = slip
        rel = (
            f"d {ey.name}/dt = {r:.4g} * {ex.name}"
            if how == "derivative"
            else (f"{ey.name} = {r:.4g} * {ex.name}")
        )
        raise table.fail(
            f"columns {ey.column!r} ({ey.kind} {ey.name}) and {ex.column!r} ({ex.kind}"
            f" {ex.name}) disagree: {rel} over data rows {int(yrows[sel][0]) + 1} to"
            f" {int(yrows[sel][-1]) + 1}, where the plant has a ratio of 1; it looks as if {looks}:"
            f" {sets} in the column map"
        )


# -- reading --------------------------------------------------------------------------------
def read_log(path: str | Path, plant: Plant, columns: str | Path | ColumnMap | None = None) -> Log:
    """Read a measured log (CSV or Parquet) for ``plant``.

    ``columns`` is a column map (a TOML path or a :class:`ColumnMap`) for a foreign log; without
    it the file must be a trajectory as ``counterfault simulate`` writes it, of which only the
    measured channels and the known inputs are read.  Raises :class:`LogError` naming the
    column and data row of the first problem.
    """
    p = Path(path)
    cmap = load_column_map(columns) if isinstance(columns, (str, Path)) else columns
    if cmap is not None and not isinstance(cmap, ColumnMap):
        raise LogError(f"columns must be a column-map path or a ColumnMap, got {cmap!r}")
    delimiter = cmap.delimiter if cmap is not None else ","
    table = _open(p, delimiter)
    dup = sorted({c for c in table.names if table.names.count(c) > 1})
    if dup:
        raise table.fail(f"column(s) {dup} appear more than once in the header")
    if table.csv and len(table.names) == 1:
        raise table.fail(
            f"not a table: the first line has a single field {table.names[0][:60]!r} with"
            f" delimiter {delimiter!r} (a log has a time column and at least one channel; set"
            " delimiter in the column map if the file uses another separator)"
        )
    if cmap is None:
        tspec, entries = _trajectory_plan(table, plant)
    else:
        tspec, entries = _mapped_plan(table, plant, cmap)
    cols = list(dict.fromkeys([tspec.column] + [e.column for e in entries]))
    n, data = _read(table, cols, delimiter)
    conv = {c: _numbers(table, c, data[c]) for c in cols}
    # trailing rows with nothing in them (a blank last line) are not data
    anyv = np.zeros(n, dtype=bool)
    for _, present in conv.values():
        anyv |= present
    n = int(np.flatnonzero(anyv)[-1]) + 1 if anyv.any() else 0
    if n == 0:
        raise table.fail("no data rows (only a header)")
    conv = {c: (v[:n], pr[:n]) for c, (v, pr) in conv.items()}

    traw, tpresent = conv[tspec.column]
    if not tpresent.all():
        j = int(np.flatnonzero(~tpresent)[0])
        raise table.fail(f"{table.where(tspec.column, j + 1)}: no time")
    bad = np.flatnonzero(~np.isfinite(traw))
    if bad.size:
        j = int(bad[0])
        raise table.fail(
            f"{table.where(tspec.column, j + 1)}: time {float(traw[j])!r} is not finite"
        )
    t = _scaled(traw, tspec.scale, tspec.offset)
    t = UNITS[tspec.unit].to_si(t)
    d = np.diff(t)
    bad = np.flatnonzero(~(d > 0))
    if bad.size:
        j = int(bad[0])
        how = "repeats the time of" if d[j] == 0 else "is before"
        raise table.fail(
            f"{table.where(tspec.column, j + 2)}: time {float(t[j + 1])!r} s {how} data row {j + 1}"
            f" ({float(t[j])!r} s); times must be strictly increasing"
        )

    anyv = np.zeros(n, dtype=bool)
    got: dict[tuple[str, str], tuple[_Entry, np.ndarray, np.ndarray, np.ndarray]] = {}
    for e in entries:
        raw, present = conv[e.column]
        full = bool(present.all())
        rows = np.arange(n) if full else np.flatnonzero(present)
        if not rows.size:
            raise table.fail(f"column {e.column!r} ({e.kind} {e.name}) has no values")
        anyv |= present
        vals = raw if full else raw[rows]
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            j = int(rows[bad[0]])
            raise table.fail(
                f"{table.where(e.column, j + 1)} ({e.kind} {e.name}):"
                f" value {float(raw[j])!r} is not finite"
            )
        vals = _scaled(vals, e.scale, e.offset)
        si = UNITS[e.unit].to_si(vals) if e.unit in UNITS else vals
        _check_range(table, e, vals, si, rows)
        got[(e.kind, e.name)] = (e, t if full else t[rows], si, rows)
    empty = np.flatnonzero(~anyv)
    if empty.size:
        j = int(empty[0])
        raise table.fail(
            f"data row {j + 1}{f' (line {j + 2})' if table.csv else ''}: a time but no value"
            " in any channel or input"
        )
    _check_kinematics(table, plant, got)

    channels: dict[str, Channel] = {}
    inputs: dict[str, Channel] = {}
    for e, ts, vs, _ in got.values():
        if e.kind == "channel":
            if cmap is None:  # a trajectory holds each sample until the next: undo the hold
                ts, vs = held_samples(ts, vs, plant.sensor(e.name).rate)
            channels[e.name] = Channel(ts, vs, e.si)
        else:
            if cmap is None and e.name in plant.actuators:  # a command held per control tick
                ts, vs = held_samples(ts, vs, plant.sensor(plant.controlled).rate)
            inputs[e.name] = Channel(ts, vs, e.si)
    log = Log(str(p), channels, inputs)
    log.check(plant)
    return log


def _scaled(x: np.ndarray, scale: float, offset: float) -> np.ndarray:
    if scale != 1.0:
        x = x * scale
    if offset != 0.0:
        x = x + offset
    return x
