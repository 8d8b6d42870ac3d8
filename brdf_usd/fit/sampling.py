"""Subsampling that keeps the peak: stratified over theta_h, Poisson within, inverse-probability
weights (Horvitz-Thompson).

Step 1 of the solver (:mod:`brdf_usd.fit`'s docstring): the subsampled metric sums are unbiased
estimates of the full ones.
"""

from __future__ import annotations

import numpy as np

from .metrics import PEAK_DEG
from .problem import _Data

#: Number of non-peak samples the solver aims for.
TARGET_SAMPLES = 16_000
#: Number of theta_h strata (uniform in sqrt(theta_h)).
N_STRATA = 48


def _subsample(d: _Data, rng: np.random.Generator, target: int, keep_peak: bool = True) -> _Data:
    """Stratified Poisson subsample over theta_h that keeps every peak sample (unbiased sums)."""
    n, n_strata, peak_deg = len(d), N_STRATA, (PEAK_DEG if keep_peak else 0.0)
    if n <= target:
        return d
    theta_h = np.arccos(d.ch)
    s = np.minimum((np.sqrt(theta_h / (np.pi / 2)) * n_strata).astype(np.intp), n_strata - 1)
    count = np.bincount(s, minlength=n_strata).astype(np.float64)
    mass = np.bincount(s, weights=d.w.sum(axis=1), minlength=n_strata)
    nonempty = max(int((count > 0).sum()), 1)
    quota = target * (0.5 / nonempty + 0.5 * mass / max(mass.sum(), 1e-300))
    prob = np.where(count > 0, np.minimum(1.0, quota / np.maximum(count, 1.0)), 1.0)
    p = prob[s]
    p[theta_h < np.radians(peak_deg)] = 1.0
    keep = np.flatnonzero(rng.random(n) < p)
    return d.take(keep, 1.0 / p[keep])


__all__ = ["N_STRATA", "TARGET_SAMPLES"]
