"""The case: everything one counterfactual comparison needs, built once, frozen.

A :class:`Case` is the runtime object the responsibility domain works on (never the scenario
file's schema, which ``counterfault.io`` turns into a Case):

* the *setup*: the plant, the controller, the exogenous inputs, the sensors, the simulation
  options, the noise seed and the nominal (design) parameters the controller's feed-forward and
  the relative fault magnitudes were computed from;
* the *factual world* (faults resolved to SI magnitudes, interventions, initial state);
* the *removal sets*, one counterfactual world ``do(S = 0)`` each;
* how worlds are scored (the settings of the plant's symptom set, e.g. the motor's
  ``ScoreSettings``, and the symptoms scored) and, if given, the success criteria of a study.

A Case checks itself on construction and raises :class:`CaseError` (a ``ValueError``) naming
the field.  To analyse another factual world with the same setup (an estimated one, a drawn
motor) copy the case: ``dataclasses.replace(case, factual=world)``; the comparison worlds are
built from (case, factual world, removal sets) by
:func:`counterfault.responsibility.worlds.comparison_worlds`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from counterfault.control.controller import Controller
from counterfault.responsibility.errors import CaseError
from counterfault.scm.interventions import World
from counterfault.scm.model import Plant
from counterfault.sensors.measurement import SensorConfig
from counterfault.sim.engine import Exogenous, SimOptions

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.responsibility.criteria import Criterion

__all__ = ["Case", "CaseError", "check_removal_sets"]


@dataclass(frozen=True)
class Case:
    """One counterfactual comparison: setup, factual world, removal sets, score settings.

    ``nominal`` [SI] are the analyst's (design) parameters: the controller's feed-forward gains
    come from them in every world.  ``fixed`` are parameters the factual faults' shapes set
    (e.g. the angle of a sector fault); they are kept when the factual world's parameters are
    replaced (:func:`~counterfault.responsibility.worlds.factual_with_parameters`).  ``options``
    are the analysis run's options (``record_rate`` for the figures, None for none).
    ``settings`` (default: the plant symptom set's defaults for ``symptoms`` and the
    controller's ``u_max``) say how worlds are scored.
    """

    name: str
    plant: Plant
    factual: World
    removals: tuple[tuple[str, ...], ...]
    controller: Controller | tuple[Controller, ...]
    exogenous: Exogenous
    sensors: SensorConfig
    options: SimOptions
    seed: int = 0
    nominal: Mapping[str, float] = field(default_factory=dict)
    fixed: Mapping[str, float] = field(default_factory=dict)
    settings: Any = None  # default: the plant's symptom set's, see the class doc
    symptoms: tuple[str, ...] = ()
    criteria: tuple[Criterion, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "nominal", MappingProxyType(dict(self.nominal)))
        object.__setattr__(self, "fixed", MappingProxyType(dict(self.fixed)))
        object.__setattr__(self, "removals", tuple(tuple(s) for s in self.removals))
        object.__setattr__(self, "symptoms", tuple(self.symptoms))
        object.__setattr__(self, "criteria", tuple(self.criteria))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise CaseError(f"seed: must be an integer >= 0, got {self.seed!r}")
        sym = self.plant.symptoms
        if sym is None:
            raise CaseError(f"plant: {self.plant.name} declares no symptoms to score")
        if not self.symptoms:
            object.__setattr__(self, "symptoms", tuple(sym.default))
        bad = [s for s in self.symptoms if s not in sym.names]
        if bad:
            raise CaseError(f"symptoms: unknown {bad}; {self.plant.name}'s: {list(sym.names)}")
        if self.settings is None:  # the symptom set's defaults, for the case's symptoms
            u_max = getattr(self.controller, "u_max", None)
            if u_max is None:
                raise CaseError(
                    "settings: no score settings, and the controller has no u_max to take the"
                    " plant's default settings with"
                )
            try:
                st = sym.settings({"symptoms": list(self.symptoms)}, float(u_max))
            except (KeyError, TypeError, ValueError) as exc:
                raise CaseError(f"settings: the plant's default settings failed: {exc}") from None
            object.__setattr__(self, "settings", st)
        try:
            self.factual.validate(self.plant)
        except ValueError as exc:
            raise CaseError(f"factual: {exc}") from None
        unknown = [p for p in self.nominal if p not in self.plant.parameter_names]
        if unknown:
            raise CaseError(f"nominal: unknown parameter(s) {unknown} of {self.plant.name}")
        check_removal_sets(self.plant, self.removals)

    @property
    def active(self) -> tuple[str, ...]:
        """The faults active in the factual world (non-zero magnitude)."""
        return self.factual.active


def check_removal_sets(plant: Plant, sets: tuple[tuple[str, ...], ...]) -> None:
    """Every set names known faults, each once; no set is empty or listed twice."""
    if not sets:
        raise CaseError(
            "removals: no counterfactual world to compare (the factual world has no active fault?)"
        )
    for i, r in enumerate(sets):
        if not r:
            raise CaseError(f"removals[{i}]: a removal set must name at least one fault")
        for j, f in enumerate(r):
            if f not in plant.fault_ids:
                raise CaseError(
                    f"removals[{i}][{j}]: {f!r} is not a fault of {plant.name};"
                    f" known: {list(plant.fault_ids)}"
                )
        if len(set(r)) != len(r):
            raise CaseError(f"removals[{i}]: a fault is named twice: {r}")
    if len(set(sets)) != len(sets):
        raise CaseError(f"removals: a removal set is listed twice: {list(sets)}")
