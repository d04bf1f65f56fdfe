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
