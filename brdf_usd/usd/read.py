"""A measured material's stored fit and edit, read and checked against its file: the current
fit (:func:`current_fit`) and the edited parameters (:func:`resolve_edit`) that the stage
operations (:mod:`.ops`, :mod:`.interpolate`, :mod:`.publish`) start from.

It reads through :mod:`.stage` and :mod:`.author` only, and no operation module.
"""

from __future__ import annotations

from ..edit.transfer import TRANSFERS
from ..errors import BrdfUsdError, HashMismatchError, ParameterValueError, StageError, choices
from . import author as A
from . import schema as S
from .stage import MeasuredMaterial, authoring_layer

DEFAULT_MODEL = "ggx"
#: The tokens of ``brdf:edit:blendMode`` (schemas/schema.usda).
BLEND_MODES = ("fixed", "auto")


def current_fit(material: MeasuredMaterial, model: str | None = None,
                sha256: str | None = None) -> A.StageFit:
    """The fit of ``model`` (default: the edit's model, else ggx, else the first fit) that
    matches the measured file; :class:`HashMismatchError` when it is stale, :class:`StageError`
    when there is none."""
    prim = material.prim
    fits = A.read_fits(prim)
    if model is None:
        edit = A.read_edit(prim)
        if edit is not None:
            model = edit.model
        elif DEFAULT_MODEL in fits:
            model = DEFAULT_MODEL
        elif fits:
            model = next(iter(fits))
        else:
            raise StageError(
                f"{material.path}: has no fit; run `usdbrdf fit {_root(prim)}` first"
            )
    f = fits.get(model)
    if f is None:
        raise StageError(
            f"{material.path}: has no {model!r} fit (fits: {choices(fits)}); run "
            f"`usdbrdf fit {_root(prim)} --model {model}`"
        )
    sha = sha256 or material.sha256()
    if f.sha256 != sha:
        raise HashMismatchError(
            f"{material.path}: measured file {material.file} changed since its {model!r} fit "
            f"(sha256 {sha[:12]}, fit made on {f.sha256[:12] or 'unknown'}); refit with "
            f"`usdbrdf fit {_root(prim)} --model {model}`"
        )
    return f


def _root(prim) -> str:
    return prim.GetStage().GetRootLayer().realPath


def resolve_edit(material: MeasuredMaterial, sha256: str | None = None):
    """(base fit, edit, edited parameters) of a material; edit and params None if unedited.

    The edited parameters are the current fit plus the stored deltas, checked against the
    model's bounds (:class:`ParameterValueError` names the prim and parameter otherwise).
    """
    from ..edit import apply_deltas
    from ..models import MODELS

    edit = A.read_edit(material.prim)
    base = current_fit(material, edit.model if edit else None, sha256)
    if edit is None:
        return base, None, None
    model = MODELS[edit.model]
    try:
        params = model.check(apply_deltas(model, base.params, edit.deltas))
    except BrdfUsdError as exc:
        raise ParameterValueError(f"{material.path}: edit out of bounds: {exc}") from None
    if edit.blend_mode not in BLEND_MODES:
        raise ParameterValueError(
            f"{material.path}: {S.EDIT_BLEND_MODE} = {edit.blend_mode!r} (authored in "
            f"{authoring_layer(material.prim.GetAttribute(S.EDIT_BLEND_MODE))}) is not one of "
            f"{choices(BLEND_MODES)}")
    if edit.blend_mode == "fixed" and not 0.0 <= edit.blend <= 1.0:
        raise ParameterValueError(
            f"{material.path}: {S.EDIT_BLEND} = {edit.blend:g} is outside [0, 1]")
    if edit.transfer not in TRANSFERS:
        raise ParameterValueError(
            f"{material.path}: {S.EDIT_TRANSFER} = {edit.transfer!r} (authored in "
            f"{authoring_layer(material.prim.GetAttribute(S.EDIT_TRANSFER))}) is not one of "
            f"{choices(TRANSFERS)}")
    return base, edit, params


def log_error(fit) -> float | None:
    """A stored fit's log-metric error (None for another metric): the auto transfer's tau."""
    return fit.error if fit.metric == "log" else None


__all__ = ["BLEND_MODES", "DEFAULT_MODEL", "current_fit", "log_error", "resolve_edit"]
