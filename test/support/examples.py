"""How many hypothesis examples a property or fuzz test runs.

``make test`` runs each test's ``quick`` count (the fuzz streams derandomised: the same
every run); ``make fuzz`` sets MRF_FUZZ_SCALE=20 and runs 20 x each test's ``full`` count,
fresh random ones. The ``full`` counts are the ones these tests ran in every ``make test``
before the suite had to fit in 150 s.
"""

from __future__ import annotations

import os

FUZZ_SCALE = float(os.environ["MRF_FUZZ_SCALE"]) if os.environ.get("MRF_FUZZ_SCALE") else None
"""MRF_FUZZ_SCALE (``make fuzz``: 20), or None in ``make test``."""
DERANDOMIZE = FUZZ_SCALE is None
"""make test's fuzz streams are the same every run; make fuzz's are fresh."""


def examples(quick: int, full: int) -> int:
    """``quick`` examples in make test, ``full`` x MRF_FUZZ_SCALE under make fuzz."""
    return quick if FUZZ_SCALE is None else max(1, round(full * FUZZ_SCALE))
