"""What a preview shades: measured, analytic or edited, the model's shader parameter slots, and
the numpy evaluation of the same BRDF (the reference the GLSL is tested against).

The edited shading is the residual transfer of :mod:`brdf_usd.edit.transfer` from rho(p_fit) to
rho(p_edit) where measured, blended toward rho(p_edit); :meth:`Shading.for_editor` takes the
transfer, eps and tau from an :class:`~brdf_usd.edit.EditSession`, as the table edit uses them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..edit.energy import ROWS, energy_factor
from ..edit.transfer import DEFAULT_TRANSFER, TAU, check_transfer, eps_for, shape_params, transfer
from ..errors import ParameterValueError, UnknownModelError, choices
from .tables import adapter

#: What a preview can show.
SHADES = ("measured", "analytic", "edited")
#: Parameter slots of the shaders (vec3 each; scalars are repeated).
N_PARAMS = 5
#: The uniform slot order of each model's GLSL (brdf_usd/render/glsl/<model>.glsl).
GLSL_PARAMS: dict[str, tuple[str, ...]] = {
    "ggx": ("diffuse", "specular", "roughness"),
    "ashikhmin_shirley": ("diffuse", "specular", "exponent"),
    "abc": ("diffuse", "A", "B", "C", "ior"),
    "lambert": ("diffuse",),
}
INTERPOLATIONS = ("linear", "nearest")


def get_model(name: str):
    """The :class:`~brdf_usd.models.base.Model` of a name the shaders know."""
    from ..models import LAMBERT, MODELS

    if name not in GLSL_PARAMS:
        raise UnknownModelError(
            f"no GLSL preview for model {name!r}; valid models: {choices(GLSL_PARAMS)}"
        )
    return LAMBERT if name == "lambert" else MODELS[name]


def pack_params(model: str, params: Mapping | None) -> np.ndarray:
    """Checked parameters as the shaders' (N_PARAMS, 3) float32 slots."""
    p = get_model(model).check(params or {})
    out = np.zeros((N_PARAMS, 3), np.float32)
    for i, name in enumerate(GLSL_PARAMS[model]):
        out[i] = np.broadcast_to(np.asarray(p[name], np.float64), 3)
    return out


@dataclass(frozen=True)
class Shading:
    """What a preview shows: ``shade`` (``"measured"``, ``"analytic"`` or ``"edited"``).

    ``analytic`` shows ``model`` at ``fit_params``; ``edited`` shows the differential edit of
    the measured table: the residual transfer ``transfer`` (:mod:`brdf_usd.edit.transfer`, with its
    regulariser ``eps`` in 1/sr per channel and ``tau``) of the measurement from
    rho(fit_params) to rho(edited_params) where measured, blended toward rho(edited_params) by
    ``blend`` (left as it is where nothing is measured, as the edit leaves unmeasured
    coefficients; 0 for MERL). :meth:`for_editor` takes all three from an
    :class:`~brdf_usd.edit.EditSession`, as the table edit uses them.
    ``interpolation`` is the measured lookup's (``"linear"`` or ``"nearest"``), as
    :meth:`MeasuredBrdf.evaluate`. ``energy`` holds the edit's energy factor table (ROWS rows
    of 3, q then p, :func:`brdf_usd.edit.energy.compose`; None: all 1), by which the
    transferred value is multiplied, ``q(theta_i) q(theta_o) p(theta_h)``, before the blend.
    """

    shade: str = "analytic"
    model: str = "ggx"
    fit_params: Mapping | None = None
    edited_params: Mapping | None = None
    blend: float = 0.0
    measured: object = field(default=None, repr=False, compare=False)
    interpolation: str = "linear"
    transfer: str = DEFAULT_TRANSFER
    eps: tuple[float, float, float] | None = None
    tau: float = TAU
    energy: tuple | None = None

    @classmethod
    def for_editor(cls, editor, edited_params: Mapping, blend: float = 0.0,
                   interpolation: str = "linear") -> Shading:
        """The ``edited`` shading of an :class:`~brdf_usd.edit.EditSession`'s edit (its model, fit,
        measurement, transfer, eps and tau)."""
        edited = editor.edited(edited_params)  # complete: what it does not name keeps the fit's
        q = editor.energy_factors(edited)
        energy = None if q is None else tuple(tuple(float(v) for v in row) for row in q)
        return cls("edited", editor.model.name, editor.fit_params, edited, blend,
                   editor.measured, interpolation, editor.transfer,
                   tuple(float(v) for v in editor.eps_rho), float(editor.tau_for(edited)),
                   energy)

    @property
    def energy_table(self) -> np.ndarray:
        """The factor table (ROWS, 3) as the shaders read it (ones when ``energy`` is None)."""
        if self.energy is None:
            return np.ones((ROWS, 3))
        return np.asarray(self.energy, np.float64).reshape(ROWS, 3)

    @property
    def eps_rho(self) -> np.ndarray:
        """The regulariser (3,) in 1/sr: ``eps``, or :func:`brdf_usd.edit.transfer.eps_for` of the
        fit."""
        if self.eps is not None:
            return np.asarray(self.eps, np.float64)
        return eps_for(self.model, get_model(self.model).check(self.fit_params or {}))

    def __post_init__(self):
        if self.shade not in SHADES:
            raise ParameterValueError(f"shade {self.shade!r} unknown; valid: {choices(SHADES)}")
        if self.interpolation not in INTERPOLATIONS:
            raise ParameterValueError(
                f"interpolation {self.interpolation!r} unknown; valid: {choices(INTERPOLATIONS)}"
            )
        if self.shade != "analytic" and self.measured is None:
            raise ParameterValueError(f"shade {self.shade!r} needs a measured BRDF")
        if not 0.0 <= float(self.blend) <= 1.0:
            raise ParameterValueError(f"blend {self.blend!r} must be in [0, 1]")
        check_transfer(self.transfer)
        if not (math.isfinite(float(self.tau)) and float(self.tau) >= 0.0):
            raise ParameterValueError(f"transfer tau {self.tau!r}: must be a finite number >= 0")
        get_model(self.model)
        if self.energy is not None:
            q = np.asarray(self.energy, np.float64)
            if q.size != ROWS * 3 or not np.all(np.isfinite(q) & (q > 0)):
                raise ParameterValueError(f"energy factors: expected {ROWS} x 3 finite "
                                          "numbers > 0")

    @property
    def table(self):
        """The texture adapter of the measured table (:func:`.tables.adapter`), None when
        analytic."""
        return None if self.shade == "analytic" else adapter(self.measured)

    @property
    def rgl(self) -> bool:
        """Whether the measured lookup is the RGL warp (rgl.glsl) rather than MERL bins."""
        return self.table is not None and self.table.format == "rgl"

    def defines(self, hardware_filter: bool = False) -> dict[str, object]:
        """Preprocessor defines of the shader variant."""
        d: dict[str, object] = {"SHADE_" + self.shade.upper(): None}
        table = self.table
        if table is not None:
            d.update(table.defines)
        if self.interpolation == "nearest":
            d["MERL_NEAREST"] = None
        elif hardware_filter and table is not None and table.texture3d:
            d["MERL_HW_FILTER"] = None
        return d

    def lookup(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rho (..., 3), measured (...,) bool) of the measured BRDF as the shaders look it up
        (its texture adapter's ``lookup``)."""
        return adapter(self.measured).lookup(self.measured, wi, wo, self.interpolation)

    def evaluate(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """The numpy evaluation of the same BRDF (float64, (..., 3)): the reference.

        Where the lookup finds nothing measured, the edit leaves the measured value as it is
        (as :func:`brdf_usd.edit.edit` leaves unmeasured coefficients; 0 for MERL).
        """
        model = get_model(self.model)
        if self.shade == "analytic":
            return model.evaluate(self.fit_params or {}, wi, wo)
        m, measured = self.lookup(wi, wo)
        if self.shade == "measured":
            return m
        fit = model.check(self.fit_params or {})
        edited = model.check(self.edited_params or {}, base=fit)
        re = model.evaluate(edited, wi, wo)
        rf = model.evaluate(fit, wi, wo)
        rs = model.evaluate(shape_params(model, fit, edited), wi, wo)
        k = energy_factor(self.energy_table, wi, wo)
        return self.edit_rho(m, measured, rf, re, rs, k)

    def edit_rho(self, m: np.ndarray, measured: np.ndarray, rf: np.ndarray, re: np.ndarray,
                 rs: np.ndarray | None = None, k: np.ndarray | float = 1.0) -> np.ndarray:
        """The edited BRDF from the looked-up measurement ``m`` (and where it is ``measured``),
        the model at the fit (``rf``), at the edit (``re``) and at the edited lobe with the
        fit's colours (``rs``, default ``rf``), and the energy factor ``k = q(theta_i)
        q(theta_o) p(theta_h)``: what edit.glsl computes."""
        t = transfer(self.transfer, m, rf, re, self.eps_rho, self.tau, rs)
        t = np.where(t >= 0.0, t * k, t)  # noise below zero keeps its value
        e = (1.0 - self.blend) * t + self.blend * re
        return np.where(measured[..., None], e, m)
