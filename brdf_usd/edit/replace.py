"""Re-placing an RGL file's samples for an edited lobe: the edit of a measurement whose lobe
changes, written on a parameterisation built for the edited lobe with the RGL writer's
functions (:mod:`brdf_usd.measured.rgl.writer`: :func:`placement_ndf`,
:func:`replacement_grid`, :func:`resample`, :func:`retro_ndf`), which know no edit."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..measured.base import MeasuredBrdf
from ..measured.rgl.brdf import RglBrdf
from ..measured.rgl.writer import placement_ndf, refill, replacement_grid, resample, retro_ndf


def _changed(model, fit_params: Mapping, params: Mapping) -> set[str]:
    base = model.check(fit_params)
    edited = model.check(params, base)
    return {n for n in model.names if not np.array_equal(np.asarray(base[n]),
                                                         np.asarray(edited[n]))}


def _slice_energy(placed: RglBrdf, source: MeasuredBrdf) -> RglBrdf:
    """``placed`` scaled reciprocally, ``q(theta_i) q(theta_o)``, so that each of its incident
    slices reflects the source's directional albedo at that elevation (both through their own
    reconstruction, by the verdict's quadrature; :func:`~.energy.slice_balance`): a reciprocal
    resampling takes each pair's value from both orders, which moves energy between the
    slices of a measurement that is not reciprocal (chm_orange: +9% at normal incidence)."""
    from ..physics import measured_albedo
    from .energy import compose, energy_factor, slice_balance

    theta = np.clip(np.asarray(placed.incident_slices, np.float64), 0.0, 0.5 * np.pi)
    q = slice_balance(placed, theta, measured_albedo(source, theta))
    swi, swo = placed.directions
    return refill(placed.replace(placed.coefficients * energy_factor(compose(q), swi, swo)))


def replace_edited(measured: MeasuredBrdf, fit, params: Mapping, blend: float | str = 0.0,
                   transfer: str = "auto", theta_i: np.ndarray | None = None,
                   resolution: int | None = None, **edit_options) -> RglBrdf:
    """An edited RGL file whose samples are placed for the edited lobe.

    ``measured`` is the source measurement, ``fit`` its fit (``.model``/``.params`` or its
    dict) and ``params`` the edited parameters, as for :func:`brdf_usd.edit`. A colour-only
    edit of an RGL source keeps its grid (the exact :meth:`RglBrdf.replace` path). Otherwise:

    - the NDF is :func:`placement_ndf` of the source's (an RGL source's own, else the
      retro-reflection NDF of its data) and the edited model's (:func:`retro_ndf` of
      rho(p_edit)): :data:`EDITED_SHARE` of the samples follow the edited lobe, the rest the
      source's features;
    - the grid is :func:`replacement_grid` (``theta_i``/``resolution`` override it): denser
      than the source's, since the source is resampled between its own samples;
    - the source is resampled there (:func:`resample`; an RGL source by its reciprocal part,
      ``reciprocal=True``, each slice then scaled back to the source's directional albedo,
      :func:`_slice_energy`: the measurement's asymmetry would otherwise follow the edit to
      the pairs it brightens, and fail the verdict's reciprocity) and the edit (measured + transfer,
      :func:`brdf_usd.edit` with ``placement="keep"``) applied to it, with ``blend="auto"``
      resolved on the source (:meth:`~brdf_usd.edit.EditSession.clamped_fraction`), so that
      the blend does not depend on where the samples fall.

    Each step depends continuously on the edit, so the table, its albedo and its verdict do.
    ``edit_options`` go to :func:`brdf_usd.edit` (e.g. ``eps``).
    """
    from ..models import resolve
    from .apply import apply_kept
    from .deltas import auto_blend, check_blend

    model_name = fit["model"] if isinstance(fit, Mapping) else fit.model
    fit_params = fit["params"] if isinstance(fit, Mapping) else fit.params
    model = resolve(model_name)
    changed = _changed(model, fit_params, params)
    if isinstance(measured, RglBrdf) and changed <= set(model.colour_names):
        return apply_kept(measured, fit, params, blend=blend, transfer=transfer, **edit_options)
    grid_theta, grid_resolution = replacement_grid(measured)
    theta_i = grid_theta if theta_i is None else theta_i
    resolution = resolution or grid_resolution
    if check_blend(blend) == "auto":
        from .session import EditSession

        errors = fit.get("errors") if isinstance(fit, Mapping) else getattr(fit, "errors", None)
        tau_error = errors.get("log") if isinstance(errors, Mapping) else None
        session = EditSession(measured, model, fit_params, prepare=False, transfer=transfer,
                              fit_error=tau_error, **edit_options)
        blend = auto_blend(session.clamped_fraction(params))
    base = model.check(fit_params)
    edited = model.check(params, base)
    source_ndf = (measured.ndf[0] if isinstance(measured, RglBrdf)
                  else retro_ndf(measured.evaluate))
    ndf = placement_ndf(source_ndf, retro_ndf(lambda wi, wo: model.evaluate(edited, wi, wo),
                                              resolution=len(source_ndf)))
    if isinstance(measured, RglBrdf):  # measured slice by slice, not reciprocal
        placed = _slice_energy(resample(measured, ndf=ndf, theta_i=theta_i,
                                        resolution=resolution, reciprocal=True), measured)
    else:  # MERL and the like are reciprocal by construction
        placed = resample(measured, ndf=ndf, theta_i=theta_i, resolution=resolution)
    return apply_kept(placed, fit, params, blend=blend, transfer=transfer, **edit_options)


__all__ = ["replace_edited"]
