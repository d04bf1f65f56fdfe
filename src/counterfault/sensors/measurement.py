"""Measurement model y = h(x) + noise: sampling rates, Gaussian noise, encoder quantisation.

The noise is an *exogenous input*: standard-normal samples drawn from a seeded generator, one
independent stream per (noise group, sensor), consumed in order.  Worlds of one comparison share
a group, so they see bit-identical noise; the samples do not depend on how a run is cut into
blocks, on the number of worlds, or on the machine.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from counterfault.scm.model import Plant


@dataclass(frozen=True)
class SensorConfig:
    """Overrides of the plant's sensor suite.

    ``sigma`` maps sensor names to noise standard deviations (in the sensor's unit);
    ``encoder_counts`` sets the angle quantum to 2 pi / counts (0 turns quantisation off);
    ``noise=False`` switches all noise off (quantisation stays).
    """

    sigma: Mapping[str, float] = field(default_factory=dict)
    encoder_counts: int | None = None
    noise: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", MappingProxyType(dict(self.sigma)))
        for k, v in self.sigma.items():
            if isinstance(v, bool) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"sensors.sigma.{k} must be a finite number >= 0, got {v!r}")
        n = self.encoder_counts
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
            raise ValueError(f"sensors.encoder_counts must be an integer >= 0, got {n!r}")

    def table(self, plant: Plant, offsets: Mapping[str, float] | None = None) -> np.ndarray:
        """SENS array of the kernel: per sensor [sigma, quantum, quantisation offset]."""
        unknown = [k for k in self.sigma if k not in {s.name for s in plant.sensors}]
        if unknown:
            raise ValueError(
                f"sensors.sigma: unknown sensor(s) {unknown};"
                f" known: {[s.name for s in plant.sensors]}"
            )
        rows = []
        for s in plant.sensors:
            sigma = self.sigma.get(s.name, s.sigma) if self.noise else 0.0
            q = s.quantum
            if s.name == plant.controlled and self.encoder_counts is not None and q > 0:
                q = 2.0 * math.pi / self.encoder_counts if self.encoder_counts else 0.0
            rows.append([sigma, q, (offsets or {}).get(s.name, 0.0)])
        return np.asarray(rows, dtype=float)


class NoiseStreams:
    """Standard-normal samples per (group, sensor), drawn in order from seeded generators."""

    def __init__(self, seeds: Sequence[int], n_sensors: int) -> None:
        self._gens = []
        for g, seed in enumerate(seeds):
            try:
                if isinstance(seed, bool):
                    raise TypeError
                value = operator.index(seed)
            except TypeError:
                raise TypeError(f"seeds[{g}] must be an integer >= 0, got {seed!r}") from None
            if value < 0:
                raise ValueError(f"seeds[{g}] must be an integer >= 0, got {seed!r}")
            children = np.random.SeedSequence(value).spawn(n_sensors)
            self._gens.append([np.random.Generator(np.random.PCG64(c)) for c in children])
        self.n_sensors = n_sensors

    def block(self, counts: Sequence[int], out: np.ndarray) -> np.ndarray:
        """Fill ``out[g, s, :counts[s]]`` with the next samples of each stream (those of
        ``gen.standard_normal``, drawn in compiled code: :mod:`counterfault.sensors.normal`)."""
        from counterfault.sensors.normal import fill_standard_normal

        for g, gens in enumerate(self._gens):
            for s, gen in enumerate(gens):
                if counts[s]:
                    fill_standard_normal(gen, out[g, s, : counts[s]])
        return out
