"""A detection threshold kept on disk per test protocol, so that every log of one test reuses it.

The calibration of :func:`counterfault.diagnosis.diagnose.diagnose` (its simulated healthy logs
and their fits) is most of a diagnosis' time, and it depends only on the test, never on the log
judged.  One calibration is stored as ``<key>.json`` in a folder (by default ``calibrations``
beside the kernel cache, ``$COUNTERFAULT_CACHE`` or ``~/.cache/counterfault``); the key is a
SHA-256 over everything the calibration reads:

- the plant's structure (name, parameters, inputs, faults, sensors, each mechanism's source);
- the test protocol: the healthy factual world's parameters, the analyst's nominal values (after
  a healthy reference log narrowed them), the controller, the exogenous profiles (reference,
  load, ambient), the sensor settings, duration, step and start time, the seed;
- the estimator settings: method, candidate faults, prior tolerances, bin width, adequacy
  limit, onset fitting, sensors; the record rate, the number of logs and the design false-alarm
  rate;
- the package version and the source of the modules that produce the number (diagnosis,
  estimation, the reduced model, the engine), so a code change never reuses a stale threshold.

A file that cannot be read or does not match its key is ignored (and overwritten).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: bump when the stored format or the meaning of a stored field changes
FORMAT = 3


def default_folder() -> Path:
    """``calibrations`` beside the kernel cache (``$COUNTERFAULT_CACHE`` or
    ``~/.cache/counterfault``)."""
    root = os.environ.get("COUNTERFAULT_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "counterfault"
    return base / "calibrations"


def _source_digest(modules: list[str]) -> str:
    h = hashlib.sha256()
    for name in modules:
        mod = sys.modules.get(name)
        path = getattr(mod, "__file__", None)
        if path and os.path.exists(path):
            h.update(name.encode())
            h.update(Path(path).read_bytes())
    return h.hexdigest()


def _version() -> str:
    """The installed package's version (read from its metadata: importing the package itself
    from here would be an import cycle, counterfault -> api -> diagnosis -> here)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("counterfault")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree, not installed
        return "unknown"


def _num(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else repr(v)
    return v


def key(ctx: Any, n: int, rate: float, false_alarm: float) -> tuple[str, dict[str, Any]]:
    """The cache key of one calibration (hex digest) and the description it hashes."""
    from counterfault.abduction.estimate import reduced_model

    case, plant = ctx.case, ctx.plant
    rm = reduced_model(plant) if ctx.method == "reduced" else None
    modules = [
        "counterfault.diagnosis.diagnose",
        "counterfault.abduction.estimate",
        "counterfault.abduction.problem",
        "counterfault.abduction.generic",
        "counterfault.abduction.decoupled",
        "counterfault.abduction.log",
        "counterfault.sim.engine",
        "counterfault.sim.codegen",
    ] + ([rm.__name__] if rm is not None else [])
    o = case.options
    desc: dict[str, Any] = {
        "format": FORMAT,
        "version": _version(),
        "sources": _source_digest(modules),
        "plant": {
            "name": plant.name,
            "parameters": list(plant.parameter_names),
            "inputs": list(plant.input_names),
            "faults": list(plant.fault_ids),
            "sensors": [repr(s) for s in plant.sensors],
            "mechanisms": {k: v.source for k, v in plant.mechanisms().items()},
        },
        "protocol": {
            "parameters": {k: _num(float(v)) for k, v in sorted(case.factual.parameters.items())},
            "initial": {k: _num(float(v)) for k, v in sorted((case.factual.initial or {}).items())},
            "nominal": {k: _num(float(v)) for k, v in sorted(ctx.nominal.items())},
            "controller": repr(case.controller),
            "exogenous": repr(case.exogenous),
            "sensors": repr(case.sensors),
            "duration": o.duration,
            "dt": o.dt,
            "t0": o.t0,
            "seed": case.seed,
        },
        "estimator": {
            "method": ctx.method,
            "candidates": list(ctx.cands),
            "tolerances": {k: _num(float(v)) for k, v in sorted(ctx.prior_tolerances().items())},
            "common": {k: _num(v) for k, v in sorted(ctx.common.items())},
            "fit_onsets": ctx.fit_onsets,
            "sensors": list(ctx.sensors),
        },
        "rate": rate,
        "logs": n,
        "false_alarm": false_alarm,
    }
    text = json.dumps(desc, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:32], desc


def load(folder: Path, k: str) -> tuple[dict[str, Any], Path] | None:
    """The calibration's fields stored under key ``k`` in ``folder`` (the arguments of
    :class:`counterfault.diagnosis.diagnose.Calibration`) and its path, or None."""
    path = Path(folder) / f"{k}.json"
    try:
        d = json.loads(path.read_text())
        if d.get("key") != k or d.get("format") != FORMAT:
            return None
        c = d["calibration"]
        fields = {
            "statistics": tuple(float(v) for v in c["statistics"]),
            "chi2_scale": float(c["chi2_scale"]),
            "threshold": float(c["threshold"]),
            "method": str(c["method"]),
            "false_alarm": float(c["false_alarm"]),
            "alternatives": tuple(str(f) for f in c["alternatives"]),
            "nominal": {str(n): float(v) for n, v in c["nominal"].items()},
            "healthy_rms": float(c.get("healthy_rms", 0.0)),
            "healthy_structure": float(c.get("healthy_structure", 0.0)),
            "offsets": {
                str(n): tuple(float(x) for x in v) for n, v in c.get("offsets", {}).items()
            },
            "fit_onsets": bool(c.get("fit_onsets", False)),
        }
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return fields, path


def store(folder: Path, k: str, desc: dict[str, Any], cal: Any, seconds: float) -> Path:
    """Write ``cal`` under key ``k`` (atomically: a reader never sees half a file)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = {
        "format": FORMAT,
        "key": k,
        "made": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "seconds": seconds,
        "calibration": {
            "statistics": list(cal.statistics),
            "chi2_scale": cal.chi2_scale,
            "threshold": cal.threshold,
            "method": cal.method,
            "false_alarm": cal.false_alarm,
            "alternatives": list(cal.alternatives),
            "nominal": dict(cal.nominal),
            "healthy_rms": cal.healthy_rms,
            "healthy_structure": cal.healthy_structure,
            "offsets": {n: [_num(x) for x in v] for n, v in cal.offsets.items()},
            "fit_onsets": cal.fit_onsets,
        },
        "described": desc,
    }
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{k}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(d, fh, indent=1, default=repr)
    path = folder / f"{k}.json"
    os.replace(tmp, path)
    return path
