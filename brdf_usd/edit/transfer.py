"""The residual transfer of the differential edit: how the edit of the fit reaches a coefficient.

One formula per coefficient, written once (``brdf_usd/edit/_transfer_kernels.py``: numba functions
that the edit kernels inline and that :func:`transfer` vectorises for numpy, or for the ratio, a
product and a quotient, runs as numpy expressions from the same source;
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
transfer scales it, and trusted less where the edit changes the model's *colour* by a large
factor; then renormalised so that the edit keeps the measurement's energy
(:mod:`brdf_usd.edit.energy`)::

    u = max(e + r g, c g / 2)                         # = c g + eps (e - f) / (f + eps)
    h = (e + eps) / (es + eps)                        # the colour change alone
    w = 1 / (1 + (h - 1)^2 / (h tau^2))              # 1 where the colours do not change
    T = e + w (u - e)                                 # computed with one division
    T <- T q(theta_i) q(theta_o) p(theta_h)           # energy kept (brdf_usd.edit.energy)

with ``es = s rho(p_shape)``, the model at the edit's nonlinear (lobe) parameters with the fit's
colours (:func:`shape_params`; ``es = f`` for a colour-only edit, ``es = e`` for a lobe-only
one). A lobe edit (roughness, exponent, B, C, ior) is therefore carried as the ratio transfer
carries it: the measured detail ``c / f`` rides on the edited lobe, sample by sample, and is
never shrunk toward the analytic model, however much the lobe changes; the energy
renormalisation then removes what the ratio adds or takes away (a residual that is brighter
than the fit where the edit raises the lobe). A colour edit that multiplies a channel by a
large factor (blue to white) would multiply that channel's residual, measured against little
energy, by the same factor: that residual is shrunk toward the edited model, as a Wiener filter
shrinks noise, where the colour change is large.

- A zero edit (``e == f == es``) gives ``g = 1``, ``w = 1`` and ``T = u = c`` (and the editor
  returns the source's own array, bit for bit).
- Where the measurement equals the fit (``r = 0``) ``T = e`` for any edit before the
  renormalisation.
- Where ``c < 0`` (measurement noise below zero, as in some RGL files) there is no ratio to
  carry: ``T = max(c + e - f, c)``, the additive transfer floored at ``c``, and the energy
  factors leave it as it is.
- Where ``c > 0``, ``u >= c g / 2 > 0`` and ``T`` is a convex combination of ``u`` and ``e >= 0``:
  never zero, never negative. The floor ``c g / 2`` binds only where the measurement lies below
  ``eps`` under a model that the edit lowers.
- ``w`` is ``1 / (1 + (ln h / tau)^2)`` to second order in ``ln h`` without a logarithm,
  symmetric in ``h`` and ``1 / h``.

``tau`` says how far the residual of this material can be trusted to carry over a colour
change, and it is decided from material A alone, by its fit's log-metric error ``E``
(:mod:`brdf_usd.fit`): a residual no larger than the level ``NOISE_LOG`` of the material's own
detail carries no structure worth moving, so it is shrunk the way a Wiener filter shrinks
noise::

    tau = TAU * max(TRUST_MIN, 1 - (NOISE_LOG / E)^2)

(``TRUST_MIN`` keeps a small edit of a well-fitted material close to its measurement: the
transfer is continuous in the edit). ``eps_rho`` regularises ``g`` where the model predicts
almost nothing: per channel, ``EPS_REL`` times the fit's Lambertian-equivalent level
``albedo(p_fit; theta_i = 0) / pi`` (:func:`eps_for`), a dark channel's albedo floored at 1% of
the brightest channel's.

Earlier, ``"auto"`` also shrank ``tau`` with the lobe change of the edit; a roughness edit of
gold-metallic-paint (0.56 -> 0.28) then kept 3% of the measured detail. The measures of
``usdbrdf bench --area method`` (retention, energy, plausibility and the siblings) chose the
present form; a residual moved with the lobe (looked up at the half-vector angle scaled by the
lobe-width ratio) kept the energy without renormalisation but not the detail's size (docs,
"Edit transfers").

The constants were chosen on the seven sibling pairs of ``usdbrdf bench --area method`` and
checked on thirteen pairs that played no part in choosing them (README, "Method").
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..errors import ParameterValueError, choices
from ._transfer_codes import ADDITIVE, AUTO, RATIO, TRANSFERS

DEFAULT_TRANSFER = "auto"
#: eps_rho per channel, relative to the fit's Lambertian-equivalent level albedo / pi.
EPS_REL = 1e-4
#: Log-metric fit error at or below which a residual counts as the material's own detail.
NOISE_LOG = 0.004
#: Scale of the colour change ``|ln h|`` over which ``"auto"`` halves its trust in the residual
#: of a well-structured residual (``E >> NOISE_LOG``).
TAU = 0.5
#: Measured samples (at most) over which an editor made without a fit error estimates it.
LOBE_SAMPLES = 1 << 16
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


def eps_for(model, params: Mapping, eps_rel: float = EPS_REL, rho=None) -> np.ndarray:
    """eps_rho (3,) in 1/sr: ``eps_rel`` times the fit's albedo at normal incidence over pi,
    per channel, the albedo floored at 1% of the brightest channel's (eps >= 1e-300); ``rho``:
    the model's evaluator for :func:`~brdf_usd.physics.model_albedo`."""
    from ..physics import model_albedo

    a = np.asarray(model_albedo(model, params, np.array([0.0]), rho)[0], np.float64)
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


def shape_params(model, fit_params: Mapping, edited_params: Mapping) -> dict:
    """The model's parameters at the edit's nonlinear (lobe) parameters with the fit's colours:
    where ``es`` of ``"auto"`` is evaluated (module docstring)."""
    from ..models import resolve

    m = resolve(model)
    p = m.check(fit_params)
    edited = m.check(edited_params, base=p)
    return {**p, **{s.name: edited[s.name] for s in m.parameters if s.kind != "colour"}}


def transfer(kind: str | int, c, f, e, eps, tau: float = TAU, shape=None) -> np.ndarray:
    """The transfer of every coefficient (broadcasting), before the energy renormalisation:
    measured ``c``, fitted ``f`` and edited ``e`` model values, ``eps`` in the coefficients'
    units, and ``shape`` the model at the edited lobe with the fit's colours (``es`` of
    ``"auto"``; default ``f``: a colour-only edit)."""
    from ._transfer_kernels import ratio_one, transfer_ufunc

    k = kind if isinstance(kind, (int, np.integer)) else transfer_code(kind)
    f = np.asarray(f, np.float64)
    es = f if shape is None else np.asarray(shape, np.float64)
    if k == RATIO:  # a product and a quotient: numpy runs the same source, bit for bit,
        # without building the ufunc (0.8 s of compile where it is not cached: the energy
        # renormalisation of every edit met it)
        with np.errstate(all="ignore"):
            t = ratio_one.py_func(np.asarray(c, np.float64), f, np.asarray(e, np.float64),
                                  np.asarray(eps, np.float64))
        full = np.broadcast_shapes(np.shape(t), es.shape)
        return t if np.shape(t) == full else np.broadcast_to(t, full).copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        return transfer_ufunc()(np.int64(k), np.asarray(c, np.float64), f,
                                 np.asarray(e, np.float64), es, np.asarray(eps, np.float64),
                                 np.float64(tau))


__all__ = [
    "ADDITIVE",
    "AUTO",
    "DEFAULT_TRANSFER",
    "EPS_REL",
    "NOISE_LOG",
    "RATIO",
    "TAU",
    "TRANSFERS",
    "TRUST_MIN",
    "check_eps",
    "check_transfer",
    "eps_for",
    "shape_params",
    "tau_for",
    "transfer",
    "transfer_code",
]
