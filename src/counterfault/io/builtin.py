"""Built-in scenarios: editable TOML files shipped with the package (``counterfault/scenarios``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_DIR = "scenarios"


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (file stems), e.g. ``angle-ripple``."""
    root = resources.files("counterfault") / _DIR
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def builtin_path(name: str) -> Path | None:
    """The file of built-in scenario ``name``, or None."""
    if not name or "/" in name or "\\" in name:
        return None
    root = resources.files("counterfault") / _DIR
    cand = root / f"{name}.toml"
    return Path(str(cand)) if cand.is_file() else None


def builtin_plant_file(name: str) -> Path | None:
    """The complete plant file (TOML) of built-in plant ``name``, or None.

    ``three_tank`` is a plant file (``counterfault/plants/three_tank.toml``).  ``dc_motor`` is
    declared in Python (:mod:`counterfault.plants.dc_motor`); its equivalent plant file,
    ``examples/plants/dc_motor.toml``, declares the same plant (tests/test_plants.py) and is
    found in the package (a wheel carries it as ``counterfault/plants/dc_motor.toml``) or in
    the source tree beside it.
    """
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    cand = Path(str(resources.files("counterfault") / "plants" / f"{name}.toml"))
    if cand.is_file():
        return cand
    source_tree = Path(__file__).resolve().parents[3] / "examples" / "plants" / f"{name}.toml"
    if name == "dc_motor" and source_tree.is_file():
        return source_tree
    return None
