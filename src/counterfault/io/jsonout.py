"""Strict JSON (RFC 8259) for everything counterfault writes: no NaN or Infinity token.

A score or a rate that is undefined (NaN: no sample to average, no miss to flag) is written as
``null``; numpy scalars become Python numbers.
"""

from __future__ import annotations

import json
import math
from typing import Any


def strict(obj: Any) -> Any:
    """``obj`` with numpy scalars as Python numbers and every non-finite float as None."""
    if hasattr(obj, "item") and not isinstance(obj, (dict, list, tuple, str)):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    return obj


def to_json(obj: Any) -> str:
    """Indented, strict JSON of ``obj`` (see the module docstring)."""
    return json.dumps(strict(obj), indent=2, allow_nan=False)
