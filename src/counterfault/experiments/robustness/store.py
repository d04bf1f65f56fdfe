"""The results folder: ``study.json`` + ``runs.csv`` (one writer, CRC per row), read back."""

from __future__ import annotations

import csv
import io
import json
import os
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from counterfault.experiments.robustness.seeds import run_seeds
from counterfault.experiments.robustness.study import FORMAT, _Study
from counterfault.io.jsonout import to_json

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def _fmt(value: Any, kind: str) -> str:
    if kind == "float":
        return repr(float(value))
    if kind == "bool":
        return "True" if value else "False"
    if kind == "int":
        return str(int(value))
    return str(value)


def _parse(text: str, kind: str) -> Any:
    if kind == "float":
        return float(text)
    if kind == "bool":
        if text not in ("True", "False"):
            raise ValueError(f"not a boolean: {text!r}")
        return text == "True"
    if kind == "int":
        return int(text)
    return text


def _crc(fields: Sequence[str]) -> str:
    return f"{zlib.crc32(chr(31).join(fields).encode()):08x}"


def _read_csv(
    path: Path, columns: Sequence[tuple[str, str]], runs: int, seed: int
) -> tuple[dict[int, dict[str, Any]], int | None]:
    """Rows of a results file, checked; and the length to cut it to if its last line is
    incomplete (None if it is not; 0 if even the header was cut).  A damaged or foreign file
    raises ``ValueError``."""
    raw = path.read_bytes()
    damaged = f"out: {path} is damaged"
    cut = None
    if raw and not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        raw = raw[:cut]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{damaged} (not UTF-8 text)") from None
    if not text:
        return {}, cut
    try:
        lines = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise ValueError(f"{damaged} ({exc})") from None
    names = [c for c, _ in columns]
    if lines[0] != names:
        raise ValueError(
            f"out: {path} is not the results file of this study (its columns differ from"
            " study.json); refusing to overwrite it"
        )
    rows: dict[int, dict[str, Any]] = {}
    for n, fields in enumerate(lines[1:], start=2):
        where = f"{damaged} (line {n}"
        if len(fields) != len(names):
            raise ValueError(f"{where}: {len(fields)} fields, expected {len(names)})")
        if _crc(fields[:-1]) != fields[-1]:
            raise ValueError(f"{where}: checksum mismatch, the row was altered)")
        try:
            row = {c: _parse(v, k) for (c, k), v in zip(columns[:-1], fields, strict=False)}
        except ValueError as exc:
            raise ValueError(f"{where}: {exc})") from None
        i = row["run"]
        if not 0 <= i < runs:
            raise ValueError(f"{where}: run {i} outside 0..{runs - 1})")
        if i in rows:
            raise ValueError(f"{where}: run {i} is listed twice)")
        if row["seed"] != run_seeds(seed, i)[1]:
            raise ValueError(f"{where}: run {i} has a foreign seed)")
        rows[i] = row
    return rows, cut


class _Store:
    """``study.json`` + ``runs.csv`` in one folder; the driver is the only writer."""

    META = "study.json"
    RUNS = "runs.csv"
    SUMMARY = "summary.json"

    def __init__(self, out: Path, study: _Study) -> None:
        self.dir = out
        self.study = study
        self.columns = study.columns()
        self.names = [c for c, _ in self.columns]
        self.meta_path = out / self.META
        self.csv_path = out / self.RUNS
        self.fh: io.TextIOWrapper | None = None
        self.lock_fd: int | None = None
        self.dropped_partial = False

    # opening (and checking what is there)
    def open(self, resume: bool) -> dict[int, dict[str, Any]]:
        """Take the folder's lock, then check what is there; return the runs already done.

        The lock comes first, so that a second study started on the same folder is refused
        before it reads or writes anything.  ``resume`` needs a study to complete."""
        if self.dir.exists() and not self.dir.is_dir():
            raise ValueError(f"out: {self.dir} exists and is not a folder")
        if resume and not self.meta_path.exists() and not self.csv_path.exists():
            raise ValueError(
                f"out: nothing to resume in {self.dir} (no {self.META}); run without --resume"
                " (resume=False) to start the study there"
            )
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._lock()
            done = self._check(resume)
            self.fh = open(self.csv_path, "a", newline="", encoding="utf-8")  # noqa: SIM115
            if self.csv_path.stat().st_size == 0:  # new, or even the header write was cut
                self._write_lines([self.names])
        except OSError as exc:
            self.close()
            where = exc.filename if exc.filename is not None else self.dir
            raise ValueError(f"out: {where}: {exc.strerror or exc}") from None
        except BaseException:
            self.close()
            raise
        return done if done is not None else {}

    def _check(self, resume: bool) -> dict[int, dict[str, Any]] | None:
        want = self.study.meta()
        if self.meta_path.exists():
            have = self._read_meta()
            if not resume:
                raise ValueError(
                    f"out: {self.dir} already holds a study ({have.get('scenario')!r},"
                    f" {have.get('mode')}, {have.get('runs')} runs); pass resume=True (--resume)"
                    " to complete it, or choose another folder"
                )
            diffs = [
                f"{k}: file has {have.get(k)!r}, this study {v!r}"
                for k, v in want.items()
                if have.get(k) != v and k != "columns"
            ]
            if not diffs and have.get("columns") != want["columns"]:
                diffs.append("columns differ")
            if diffs:
                raise ValueError(
                    f"out: {self.meta_path} belongs to a different study; refusing to mix"
                    " results (" + "; ".join(diffs) + ")"
                )
            return self._read_rows() if self.csv_path.exists() else None
        if self.csv_path.exists():
            raise ValueError(
                f"out: {self.csv_path} exists without {self.META}: a foreign or damaged"
                " results file; refusing to overwrite it"
            )
        tmp = self.meta_path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(to_json(want) + "\n")
        os.replace(tmp, self.meta_path)
        return None

    def _lock(self) -> None:
        """An exclusive lock on the folder itself, held until :meth:`close`."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on POSIX
            return
        self.lock_fd = os.open(self.dir, os.O_RDONLY)
        try:
            fcntl.flock(self.lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self.lock_fd)
            self.lock_fd = None
            raise ValueError(f"out: another study is writing to {self.dir} right now") from None

    def _read_meta(self) -> dict[str, Any]:
        try:
            have = json.loads(self.meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"out: {self.meta_path} is damaged (not JSON: {exc})") from None
        if not isinstance(have, dict) or have.get("format") != FORMAT:
            raise ValueError(
                f"out: {self.meta_path} is not a counterfault robustness study (format"
                f" {have.get('format') if isinstance(have, dict) else None!r}, expected"
                f" {FORMAT!r}); refusing to overwrite it"
            )
        return have

    def _read_rows(self) -> dict[int, dict[str, Any]]:
        rows, partial = _read_csv(self.csv_path, self.columns, self.study.runs, self.study.seed)
        if partial is not None:
            # the last write was cut (the study was interrupted): that run is computed again
            with open(self.csv_path, "r+b") as fh:
                fh.truncate(partial)
            self.dropped_partial = True
        return rows

    # appending
    def _write_lines(self, lines: list[list[str]]) -> None:
        assert self.fh is not None
        buf = io.StringIO(newline="")
        w = csv.writer(buf, lineterminator="\n")
        w.writerows(lines)
        self.fh.write(buf.getvalue())
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        lines = []
        for r in rows:
            fields = [_fmt(r[c], k) for c, k in self.columns[:-1]]
            lines.append(fields + [_crc(fields)])
        if lines:
            self._write_lines(lines)

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        if self.lock_fd is not None:
            os.close(self.lock_fd)  # releases the lock
            self.lock_fd = None

    def write_json(self, name: str, data: Mapping[str, Any]) -> None:
        path = self.dir / name
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(to_json(data) + "\n")
        os.replace(tmp, path)


def load_study(out: str | os.PathLike[str]) -> tuple[dict[str, Any], pd.DataFrame]:
    """``study.json`` and the per-run table (so far) of a results folder, read and checked
    (an incomplete last line is left out, the file is not changed)."""
    import pandas as pd

    p = Path(out)
    meta_path = p / _Store.META
    if not meta_path.exists():
        raise ValueError(f"{p}: no {_Store.META} here (not a robustness study folder)")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_path} is damaged (not JSON: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path}: not a counterfault robustness study")
    columns = [(str(c), str(k)) for c, k in meta["columns"]]
    csv_path = p / _Store.RUNS
    rows = (
        _read_csv(csv_path, columns, int(meta["runs"]), int(meta["seed"]))[0]
        if (csv_path.exists())
        else {}
    )
    dtypes = {"int": "int64", "float": "float64", "bool": "bool", "str": str}
    ordered = [rows[i] for i in sorted(rows)]
    table = pd.DataFrame(
        {c: pd.Series([r[c] for r in ordered], dtype=dtypes[k]) for c, k in columns[:-1]}
    )
    return meta, table
