"""Benchmarks of the measured formats: the RGL reconstruction and the RGL -> MERL conversion.

The RGL file is synthetic (built in memory with :func:`synthetic_rgl`: the real files' layout,
8 incident elevations x 32 x 32 samples, a 128 x 128 VNDF warp of a GGX distribution, smooth
positive rgb), so the cases run anywhere. Figures (medians):

- ``measured: RGL -> MERL evaluation`` (target 3 s): parse the file and evaluate rho and the
  measured mask at the 1,458,000 MERL bin centres (``evaluate_measured``), as
  ``usdbrdf convert`` does, with the numba kernel. Baseline, timed in the same run: the
  vectorized numpy path of the same evaluation; ``per_pair_loop_ms`` is a naive per-pair
  Python loop (``evaluate`` once per pair on 2,000 pairs, scaled to the table).
- ``measured: RGL coefficient view`` (target 1 s): parse, then directions, factors, valid and
  weights of the 8,192 samples (forward warp and the solid-angle lattice).
"""

from __future__ import annotations

import time

import numpy as np

from . import Case, Result, median_time

CONVERT_TARGET_S = 3.0
VIEW_TARGET_S = 1.0

_cache: dict = {}


def synthetic_rgl(seed: int = 0, res: int = 32, n_theta: int = 8, vndf_res: int = 128,
                  alpha: float = 0.25) -> bytes:
    """The bytes of an isotropic RGB tensor file shaped like the RGL database's files.

    A GGX NDF of roughness ``alpha`` tabulated on the half-vector square, its visible-normal
    density per incident elevation (D(h) max(0, wi.h) times the square's Jacobian), constant
    sigma and smooth positive rgb with 1% noise; every sample marked measured.
    """
    from ..measured.rgl import LUMINANCE_WEIGHTS, tensor_file

    rng = np.random.default_rng(seed)
    theta_i = (np.sqrt(np.linspace(0.0, 1.0, n_theta)) * (np.pi / 2)).astype(np.float32)
    u = np.linspace(0.0, 1.0, vndf_res)
    theta_h = u**2 * (np.pi / 2)
    a2 = alpha * alpha
    d = a2 / (np.pi * (np.cos(theta_h) ** 2 * (a2 - 1) + 1) ** 2)
    ndf = np.tile(d, (2, 1)).astype(np.float32)
    phi = (2 * u - 1) * np.pi
    th, ph = np.meshgrid(theta_h, phi)  # rows: phi, columns: theta
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    jac = 2 * np.pi**2 * u[None, :] * np.sin(th)
    dd = a2 / (np.pi * (np.cos(th) ** 2 * (a2 - 1) + 1) ** 2)
    vndf = np.empty((1, n_theta, vndf_res, vndf_res), np.float32)
    for t, ti in enumerate(theta_i):
        wi = np.array([np.sin(ti), 0.0, np.cos(ti)])
        vndf[0, t] = dd * np.maximum(h @ wi, 0.0) * jac
    x = np.linspace(0.0, 1.0, res)
    base = np.exp(-3 * x)[None, :] * (1 + 0.2 * np.cos(np.pi * x)[:, None])
    colour = np.array([0.8, 0.5, 0.2])
    rgb = colour[None, :, None, None] * base[None, None] * (1 + 0.01 * rng.standard_normal(
        (n_theta, 3, res, res)))
    rgb = rgb[None].astype(np.float32)
    lum = np.einsum("ptcyx,c->ptyx", rgb.astype(np.float64), LUMINANCE_WEIGHTS).astype(np.float32)
    return tensor_file({
        "version": np.array([1, 0], np.uint32),
        "description": "synthetic GGX-like measurement",
        "phi_i": np.zeros(1, np.float32),
        "theta_i": theta_i,
        "sigma": np.ones((2, vndf_res), np.float32),
        "ndf": ndf,
        "vndf": vndf,
        "luminance": lum,
        "rgb": rgb,
        "jacobian": np.ones(1, np.uint8),
        "valid": np.packbits(np.ones(n_theta * res * res, np.uint8)),
    })


def _data() -> bytes:
    if "bytes" not in _cache:
        _cache["bytes"] = synthetic_rgl()
    return _cache["bytes"]


def run_convert(repeats: int) -> list[Result]:
    from ..measured.merl import bin_directions
    from ..measured.rgl import RglBrdf

    data = _data()
    wi, wo = bin_directions()  # cached per process by the MERL format, not part of the figure

    def once():
        RglBrdf(data).evaluate_measured(wi, wo)

    reps = max(1, min(repeats, 3))
    t = median_time(once, reps)
    from ..measured.rgl import kernel

    kept = kernel.NUMBA_MIN_PAIRS
    kernel.NUMBA_MIN_PAIRS = 1 << 62  # the vectorized numpy path
    try:
        numpy_t = median_time(once, reps, warmup=0)
    finally:
        kernel.NUMBA_MIN_PAIRS = kept
    m = RglBrdf(data)
    n = 2000
    idx = np.random.default_rng(1).integers(0, len(wi), n)
    t0 = time.perf_counter()
    for i in idx:
        m.evaluate(wi[i], wo[i])
    loop = (time.perf_counter() - t0) / n * len(wi)
    return [Result("measured: RGL -> MERL evaluation", t, CONVERT_TARGET_S, numpy_t, reps,
                   note="parse + evaluate_measured at 1,458,000 bin centres (numba kernel) vs "
                        "the vectorized numpy path",
                   extra={"pairs": len(wi), "per_pair_loop_ms": round(loop * 1e3, 1)})]


def run_view(repeats: int) -> list[Result]:
    from ..measured.rgl import RglBrdf

    data = _data()

    def once():
        m = RglBrdf(data)
        m.directions, m.factors, m.valid, m.weights  # noqa: B018

    t = median_time(once, max(1, min(repeats, 5)))
    return [Result("measured: RGL coefficient view", t, VIEW_TARGET_S, None,
                   max(1, min(repeats, 5)),
                   note="parse + directions, factors, valid, weights of 8,192 samples")]


CASES = [
    Case("measured-convert", run_convert),
    Case("measured-view", run_view),
]
