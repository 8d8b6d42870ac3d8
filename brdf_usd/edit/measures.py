"""What an edit keeps of the measurement: the residual's retention and the energy's faithfulness.

With ``c`` measured, ``f`` fit, ``e`` edited fit and ``T`` edited table (coefficients of one
sampling) and ``eps`` the transfer's regulariser in the coefficients' units:

- retention = ``||ln((T + eps) / (e + eps))|| / ||ln((c + eps) / (f + eps))||`` over the
  measured samples with both directions below ``cutoff_deg`` (the sampling's weights): 1 keeps
  the measured detail as it was, 0 is the analytic model.
- energy = ``(A_T / A_c) / (A_e / A_f)`` of the luminance of the hemispherical albedo: 1 when the
  table's brightness changes exactly as the edited model's.
"""

from __future__ import annotations

import math

import numpy as np

from ..colour import luminance

#: Incident angles of the hemispherical albedo (midpoints of 18 bands of 5 degrees).
THETA_I = np.radians(np.arange(2.5, 90.0, 5.0))


def retention(c, f, e, t, valid, weights, wi, wo, eps, cutoff_deg: float = 80.0) -> float:
    """The retention (module docstring) of (n, 3) arrays ``c, f, e, t`` with ``valid`` (n, 3),
    ``weights`` (n,), directions (n, 3) and ``eps`` (n, 3) or (3,); NaN without a residual."""
    cut = math.cos(math.radians(cutoff_deg))
    keep = (np.asarray(wi)[:, 2] >= cut) & (np.asarray(wo)[:, 2] >= cut)
    ok = np.asarray(valid) & keep[:, None]
    w = np.asarray(weights, np.float64)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        num = np.log((t + eps) / (e + eps))
        den = np.log((c + eps) / (f + eps))
        ok &= np.isfinite(num) & np.isfinite(den)
        d = float(np.sum(np.where(ok, w * den * den, 0.0)))
        n = float(np.sum(np.where(ok, w * num * num, 0.0)))
    return math.sqrt(n / d) if d > 0.0 else math.nan


def hemispherical(albedo: np.ndarray) -> np.ndarray:
    """Hemispherical albedo (3,) from directional albedo (len(THETA_I), 3) at :data:`THETA_I`
    (cosine-weighted mean)."""
    w = np.cos(THETA_I) * np.sin(THETA_I)
    return (np.asarray(albedo) * (w / w.sum())[:, None]).sum(axis=0)


def energy(source, edited, model, fit_params, edited_params) -> float:
    """``(A_T / A_c) / (A_e / A_f)`` of the luminance of hemispherical albedos (module docstring):
    measured tables ``source`` and ``edited`` through their ``evaluate`` (their own
    interpolation), the model by its quadrature (:mod:`brdf_usd.physics`)."""
    from ..physics import measured_albedo, model_albedo

    lum = [float(luminance(hemispherical(a))) for a in (
        measured_albedo(edited, THETA_I), measured_albedo(source, THETA_I),
        model_albedo(model, edited_params, THETA_I), model_albedo(model, fit_params, THETA_I))]
    return (lum[0] / lum[1]) / (lum[2] / lum[3])


__all__ = ["THETA_I", "energy", "hemispherical", "retention"]
