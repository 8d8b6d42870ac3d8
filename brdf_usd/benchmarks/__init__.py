"""Benchmark cases for ``usdbrdf bench``: one module per area, each exposing ``CASES``.

A case measures one of the project's performance figures, as a median over repeated runs, and
where it makes sense a naive baseline timed in the same process (machines are shared and noisy,
so the ratio is the robust figure). Cases build their own data (synthetic tables) so they run
anywhere.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import import_module

#: Areas, in the order ``usdbrdf bench`` runs them; each is a module here with ``CASES``.
AREAS = ("measured", "fit", "edit", "render", "usd")
#: Areas run only when asked for (``--area``): ``editor`` drives a real browser (Chromium),
#: ``library`` builds libraries on a process pool and a Dask LocalCluster (a minute or two),
#: ``startup`` times fresh processes and an empty kernel cache (a few minutes).
OPTIONAL_AREAS = ("editor", "library", "startup")


@dataclass
class Result:
    """One measured figure."""

    name: str
    median_s: float
    target_s: float | None = None
    baseline_s: float | None = None
    repeats: int = 0
    note: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        """Baseline time over our time (how many times faster than the naive baseline)."""
        if self.baseline_s is None or self.median_s <= 0:
            return None
        return self.baseline_s / self.median_s

    @property
    def ok(self) -> bool | None:
        return None if self.target_s is None else self.median_s <= self.target_s

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "median_ms": round(self.median_s * 1e3, 3),
            "target_ms": None if self.target_s is None else round(self.target_s * 1e3, 3),
            "baseline_ms": None if self.baseline_s is None else round(self.baseline_s * 1e3, 3),
            "ratio": None if self.ratio is None else round(self.ratio, 2),
            "ok": self.ok,
            "repeats": self.repeats,
            "note": self.note,
            **self.extra,
        }


@dataclass
class Case:
    """A named benchmark: ``run(repeats)`` returns its results."""

    name: str
    run: Callable[[int], list[Result]]


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cases(areas: tuple[str, ...] = AREAS) -> list[Case]:
    """All benchmark cases of the given areas (areas whose module is missing are skipped)."""
    out: list[Case] = []
    for area in areas:
        try:
            module = import_module(f"brdf_usd.benchmarks.{area}")
        except ModuleNotFoundError as exc:
            if exc.name == f"brdf_usd.benchmarks.{area}":
                continue
            raise
        out.extend(module.CASES)
    return out
