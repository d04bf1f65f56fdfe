"""Helpers of the report tests: read a report's embedded data and decode its series in Python.

The decoder here is written from the format's description (:mod:`counterfault.report.series`),
not from the encoder, so that a test of one against the other can fail.
"""

from __future__ import annotations

import base64
import json
import re
import zlib
from pathlib import Path
from typing import Any

import numpy as np

#: text with markup, for the escaping tests: shown as written, never run
EVIL = "<script>window.pwned = 1</script> & <b>bold</b>"

_DATA = re.compile(r'<script type="application/json" id="cf-data">(.*?)</script>', re.S)


def embedded(path: Path) -> dict[str, Any]:
    """The JSON object a report embeds (``cf-data``)."""
    m = _DATA.search(Path(path).read_text(encoding="utf-8"))
    assert m is not None, f"{path}: no cf-data script"
    return json.loads(m.group(1))


def decode(enc: dict[str, Any]) -> list[dict[str, Any]]:
    """Every segment of one encoded trace with ``x`` and ``y`` (NaN where missing)."""
    codes = np.frombuffer(zlib.decompress(base64.b64decode(enc["data"])), dtype="<i2")
    out = []
    for seg in enc["segments"]:
        d = codes[seg["offset"] : seg["offset"] + seg["n"]]
        q = np.cumsum(d.astype(np.int64))
        q = ((q + 32768) % 65536) - 32768  # the int16 wrap of the page's accumulation
        y = enc["lo"] + (q + 32767) * enc["scale"]
        y = np.where(q == enc["missing"], np.nan, y)
        x = seg["x0"] + seg["dx"] * np.arange(seg["n"])
        out.append(seg | {"x": x, "y": y})
    return out


def short_toml(seconds: float = 4.0, description: str | None = None) -> str:
    """The built-in overheating scenario cut to ``seconds`` (load step at half time)."""
    from counterfault.io.builtin import builtin_path

    text = builtin_path("overheating").read_text()
    text = re.sub(r"(?m)^duration = .*$", f"duration = {seconds}", text)
    text = re.sub(r"(?m)^time = 600.0.*$", f"time = {seconds / 2}", text)
    if description is not None:
        esc = description.replace("\\", "\\\\").replace('"', '\\"')
        text = re.sub(r"(?m)^description = .*$", f'description = "{esc}"', text)
    return text


_DIAGNOSIS: dict[str, Path] = {}


def diagnose_cli(folder: Path) -> Path:
    """The output folder of the shortest meaningful ``counterfault diagnose`` run, made once
    per test session (the first caller's ``folder``): the motor's test cut to 100 s (load
    step at 50 s, the description :data:`EVIL`), a log of it with viscous friction 30 times
    nominal (FMF1, the paper's fault) at 1 kHz, single faults, 3 calibration logs.  On 100 s
    the fit of FMF1 explains the log (on 40 s it does not: the start-up transient)."""
    if "out" in _DIAGNOSIS:
        return _DIAGNOSIS["out"]
    from dataclasses import replace

    from typer.testing import CliRunner

    from counterfault.cli import app
    from counterfault.io.scenario import load_scenario
    from counterfault.scm.interventions import Fault
    from counterfault.sim.engine import simulate

    folder.mkdir(parents=True, exist_ok=True)
    scen = folder / "short.toml"
    scen.write_text(short_toml(100.0, EVIL))
    case = load_scenario(str(scen)).case()
    res = simulate(
        case.plant,
        [replace(case.factual, faults=(Fault("FMF1", 30.0 * case.nominal["k_r"]),))],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=1000.0),
        sensors=case.sensors,
        seeds=(case.seed,),
        nominal=case.nominal,
    )
    log = folder / "log.parquet"
    res.frame(0).to_parquet(log)
    out = folder / "diagnosis"
    args = ["diagnose", str(scen), str(log), "--max-faults", "1", "--calibration-logs", "3"]
    r = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert f"wrote {out / 'report.html'}" in r.output.replace("\n", "")
    _DIAGNOSIS["out"] = out
    return out
