"""Standard-normal samples of a NumPy ``Generator``, drawn in compiled code.

``fill_standard_normal(gen, out)`` fills ``out`` with the next ``out.size`` samples of
``gen.standard_normal``: numba's ``Generator.standard_normal`` is NumPy's ziggurat
(``random_standard_normal`` of its ``distributions.c``) on the same bit generator, so the
samples, and the generator's state after them, are those of
``gen.standard_normal(out.size, out=out)`` (tests/test_causal_model.py checks it on several
seeds, sizes and streams drawn in pieces).  It costs about half as much here (8.5-9 ns a
sample against 16.7-16.9 ns, 2 vCPUs Xeon 2.0 GHz): NumPy calls the bit generator and the
ziggurat through function pointers per sample.  Noise is most of what the engine's helper
thread does, on a core a second study worker needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def fill_standard_normal(gen: np.random.Generator, out: np.ndarray) -> None:  # pragma: no cover
    for i in range(out.size):
        out[i] = gen.standard_normal()
