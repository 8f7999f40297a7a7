"""Wall-clock timing shared by the benchmark scripts (tests never time anything)."""

from __future__ import annotations

import statistics
import time


def median_ms(function, repeats: int) -> float:
    """The median of ``repeats`` calls of ``function()``, milliseconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(1000 * (time.perf_counter() - start))
    return statistics.median(times)
