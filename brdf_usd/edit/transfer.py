"""The residual transfer of the differential edit: how the edit of the fit reaches a coefficient.

One formula per coefficient, written once (``brdf_usd/edit/_transfer_kernels.py``: numba functions
that the edit kernels inline and that :func:`transfer` vectorises for numpy;
``render/glsl/transfer.glsl`` restates them for the GLSL previews, and the render tests compare
the two pixel by pixel). In the
units of a coefficient (``c = s rho``): ``c`` measured, ``f = s rho(p_fit)``, ``e = s rho(p_edit)``,
``eps = s eps_rho``, and the residual ``r = c - f``:

``"additive"`` (Tsirikoglou et al. 2016, the method's own)::

    T = max(min(c, 0), c + (e - f))

``"ratio"`` (the first-order edit in log space, where the log metric fitted the model)::

    g = (e + eps) / (f + eps)
    T = c g                                           # > 0 wherever c > 0

``"auto"`` (the default): the residual, scaled by the model's own change ``g`` as the ratio
transfer scales it, and trusted less where the model changes by a large factor::

    u = max(e + r g, c g / 2)                         # = c g + eps (e - f) / (f + eps)
    w = 1 / (1 + (g - 1)^2 / (g tau^2))              # 1 where the model does not change
    T = e + w (u - e)                                 # computed with one division

- A zero edit (``e == f``) gives ``g = 1``, ``w = 1`` and ``T = u = c`` (and the editor returns
  the source's own array, bit for bit).
- Where the measurement equals the fit (``r = 0``) ``T = e`` for any edit: the additive
  transfer, exactly (not only to first order).
- Where ``c > 0``, ``u >= c g / 2 > 0`` and ``T`` is a convex combination of ``u`` and ``e >= 0``:
  never zero, never negative. The floor ``c g / 2`` binds only where the measurement lies below
  ``eps`` under a model that the edit lowers.
- ``w`` is ``1 / (1 + (ln g / tau)^2)`` to second order in ``ln g`` without a logarithm (four
  flops), symmetric in ``g`` and ``1 / g``.

``tau`` says how far the residual of this material can be trusted to carry over, and it is
decided from material A alone, by its fit's log-metric error ``E`` (:mod:`brdf_usd.fit`):
a residual no larger than the level ``NOISE_LOG`` of the material's own detail carries no
structure worth moving, so it is shrunk the way a Wiener filter shrinks noise::

    tau = TAU * max(TRUST_MIN, 1 - (NOISE_LOG / E)^2)

(``TRUST_MIN`` keeps a small edit of a well-fitted material close to its measurement: the
transfer is continuous in the edit; ``tau = 0`` would be the parametric result wherever the
model changes at all). An edit that reshapes the lobe moves the measured detail away from where
the residual was measured (the method's large edits), so ``tau`` also shrinks with the lobe
change ``L`` of the edit (:func:`lobe_change`): the RMS of ``ln g`` over the measurement's
energy, with the colours held at the fit, so a colour edit has ``L = 0``::

    tau_edit = tau / (1 + (L / LOBE_SCALE)^2) ``eps_rho`` regularises
``g`` where the model predicts almost nothing: per channel, ``EPS_REL`` times the fit's
Lambertian-equivalent level ``albedo(p_fit; theta_i = 0) / pi`` (:func:`eps_for`), a dark
channel's albedo floored at 1% of the brightest channel's.

The constants were chosen on the seven sibling pairs of ``usdbrdf bench --area method`` and
checked on thirteen pairs that played no part in choosing them (README, "Method").
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..errors import ParameterValueError, choices

#: The transfers, in the order of their numeric codes in the kernels and shaders.
TRANSFERS = ("additive", "ratio", "auto")
ADDITIVE, RATIO, AUTO = 0, 1, 2
DEFAULT_TRANSFER = "auto"
#: eps_rho per channel, relative to the fit's Lambertian-equivalent level albedo / pi.
EPS_REL = 1e-4
#: Log-metric fit error at or below which a residual counts as the material's own detail.
NOISE_LOG = 0.004
#: Scale of the model's change ``|ln g|`` over which ``"auto"`` halves its trust in the residual
#: of a well-structured residual (``E >> NOISE_LOG``).
TAU = 0.5
#: Lobe change ``L`` (RMS of ``ln g``) at which a lobe edit halves ``tau``.
LOBE_SCALE = 1.0
#: Measured samples (at most) over which :func:`lobe_change` is summed (evenly strided).
LOBE_SAMPLES = 1 << 14
#: The least trust: ``tau >= TAU * TRUST_MIN``, so that a small edit never jumps to the
#: parametric result (the transfer stays continuous in the edit, with ``T = c`` at no edit).
TRUST_MIN = 0.1


def check_transfer(name: object) -> str:
    """``name`` as a transfer of :data:`TRANSFERS`; :class:`ParameterValueError` otherwise."""
    text = name.strip().lower() if isinstance(name, str) else None
    if text not in TRANSFERS:
        raise ParameterValueError(
            f"transfer {name!r}: unknown; valid transfers: {choices(TRANSFERS)}"
        )
    return text


def transfer_code(name: str) -> int:
    """The numeric code of a transfer (kernels, shaders)."""
    return TRANSFERS.index(check_transfer(name))


def check_eps(eps: object) -> float:
    """A relative eps (finite, >= 0); :class:`ParameterValueError` otherwise."""
    try:
        v = float(eps)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(eps, bool) or not (math.isfinite(v) and v >= 0.0):
        raise ParameterValueError(f"transfer eps {eps!r}: must be a finite number >= 0")
    return v


def eps_for(model, params: Mapping, eps_rel: float = EPS_REL) -> np.ndarray:
    """eps_rho (3,) in 1/sr: ``eps_rel`` times the fit's albedo at normal incidence over pi,
    per channel, the albedo floored at 1% of the brightest channel's (eps >= 1e-300)."""
    from ..physics import model_albedo

    a = np.asarray(model_albedo(model, params, np.array([0.0]))[0], np.float64)
    a = np.where(np.isfinite(a), np.maximum(a, 0.0), 0.0)
    level = np.maximum(a, 0.01 * a.max())  # a black channel gets 1% of the brightest one's
    return np.maximum(check_eps(eps_rel) * level / math.pi, 1e-300)


def tau_for(log_error: float | None) -> float:
    """``tau`` of ``"auto"`` from the fit's log-metric error (module docstring); ``TAU`` when
    the error is unknown."""
    if log_error is None or not math.isfinite(float(log_error)):
        return TAU
    e = max(float(log_error), 0.0)
    trust = 1.0 - (NOISE_LOG / e) ** 2 if e > 0.0 else 0.0
    return TAU * max(trust, TRUST_MIN)


def lobe_change(model, fit_params: Mapping, edited_params: Mapping, wi: np.ndarray,
                wo: np.ndarray, energy: np.ndarray, eps: np.ndarray) -> float:
    """``L``: the energy-weighted RMS of ``ln((rho_s + eps) / (rho_fit + eps))`` at the sample
    directions ``wi, wo`` (n, 3), with ``rho_s`` the model at the edit's nonlinear (lobe)
    parameters and the fit's colours, ``energy`` (n, 3) the weight of each sample and channel
    (the measurement's projected-solid-angle energy); 0 for an edit of colours only."""
    from ..models import resolve

    m = resolve(model)
    p = m.check(fit_params)
    edited = m.check(edited_params, base=p)
    shape = {**p, **{s.name: edited[s.name] for s in m.parameters if s.kind != "colour"}}
    if shape == p:
        return 0.0
    e = np.asarray(eps, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        lg = np.log((m.evaluate(shape, wi, wo) + e) / (m.evaluate(p, wi, wo) + e))
    w = np.where(np.isfinite(lg), np.asarray(energy, np.float64), 0.0)
    total = float(w.sum())
    if total <= 0.0:
        return 0.0
    return float(np.sqrt(np.sum(w * np.where(np.isfinite(lg), lg, 0.0) ** 2) / total))


def lobe_tau(tau: float, lobe: float) -> float:
    """``tau / (1 + (lobe / LOBE_SCALE)^2)`` (module docstring)."""
    return float(tau) / (1.0 + (float(lobe) / LOBE_SCALE) ** 2)


def transfer(kind: str | int, c, f, e, eps, tau: float = TAU) -> np.ndarray:
    """The transfer of every coefficient (broadcasting): measured ``c``, fitted ``f`` and edited
    ``e`` model values and ``eps`` in the coefficients' units."""
    from ._transfer_kernels import transfer_ufunc

    k = kind if isinstance(kind, (int, np.integer)) else transfer_code(kind)
    with np.errstate(invalid="ignore", divide="ignore"):
        return transfer_ufunc(np.int64(k), np.asarray(c, np.float64), np.asarray(f, np.float64),
                               np.asarray(e, np.float64), np.asarray(eps, np.float64),
                               np.float64(tau))


__all__ = [
    "ADDITIVE",
    "AUTO",
    "DEFAULT_TRANSFER",
    "EPS_REL",
    "LOBE_SCALE",
    "NOISE_LOG",
    "RATIO",
    "TAU",
    "TRANSFERS",
    "TRUST_MIN",
    "check_eps",
    "check_transfer",
    "eps_for",
    "lobe_change",
    "lobe_tau",
    "tau_for",
    "transfer",
    "transfer_code",
]
