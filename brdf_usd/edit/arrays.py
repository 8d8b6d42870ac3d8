"""The arrays an edit reads: one measured BRDF against one fit, channel-major and cached.

Both paths of :class:`~brdf_usd.edit.EditSession` read them, the numpy formulas and the numba
kernels (:mod:`._kernels`), so the kernels take this one object rather than the session's
internals. With ``c_k`` the coefficients, ``s_k`` the factors and ``rho`` the fitted model::

    residual_k = c_k - s_k rho(p_fit)            (the fitted table; c_k itself where unmeasured)
    rho(p) = basis^T x(p) + offset              (linear parameters x at the fitted nonlinear ones)
    W_k = w_k max(0, cos theta_i) max(0, cos theta_o)   (projected-solid-angle weights)

Every array is read-only by convention; the fit-dependent ones are computed on first use.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property

import numpy as np

from ..measured.base import MeasuredBrdf
from ..models._numba import frozen
from ..models.base import Model, Value
from .transfer import eps_for


class EditArrays:
    """The channel-major (3, N) arrays of ``measured`` against ``model`` at ``fit_params``.

    Parameters
    ----------
    measured : the measured BRDF (any format of the protocol).
    model : the checked model.
    fit_params : the model's checked fitted parameters.
    eps : the relative eps of the ratio and auto transfers (:func:`~.transfer.eps_for`).
    kernels : the kernels bound to the model (:func:`._kernels.fast_model`), used for the
        fitted table where they apply; None computes it with numpy.

    Attributes
    ----------
    c : (3, N) coefficients (a view for channel-major formats).
    s : (3, N) factors (stride 0 where they are per channel).
    s_compact : (3, 1) per-channel factors, or (3, N) per-sample ones (what the kernels read).
    valid : (3, N) measured coefficients.
    has_negative : whether a measured coefficient is negative (the additive clamp floors there).
    wi, wo : (N, 3) sample directions.
    x_fit : the fit's linear parameters (K, 3).
    """

    def __init__(self, measured: MeasuredBrdf, model: Model, fit_params: Mapping[str, Value],
                 eps: float, kernels=None):
        self.model = model
        self.fit_params = fit_params
        self.eps = eps
        self.kernels = kernels
        c = np.asarray(measured.coefficients, np.float64)
        n = c.shape[0]
        self._measured = measured  # its weights are read on first need (RGL's cost seconds)
        self.c = np.ascontiguousarray(c.T)
        self.valid = np.ascontiguousarray(np.broadcast_to(measured.valid, (n, 3)).T)
        s = np.asarray(measured.factors, np.float64)
        self.s = np.broadcast_to(s, (n, 3)).T
        if s.ndim < 2 or s.shape[0] == 1:
            self.s_compact = np.ascontiguousarray(np.broadcast_to(s, (1, 3)).T)
        else:
            self.s_compact = np.ascontiguousarray(self.s)
        self.has_negative = bool(np.any((self.c < 0.0) & self.valid))
        self.c, self.valid = frozen(self.c), frozen(self.valid)
        self.s_compact = frozen(self.s_compact)
        self.wi, self.wo = measured.directions
        self.x_fit = np.asarray(model.to_linear(fit_params), np.float64)

    @property
    def size(self) -> int:
        """N, the number of coefficients per channel."""
        return self.c.shape[1]

    @cached_property
    def eps_rho(self) -> np.ndarray:
        """eps_rho (3,) of the ratio and auto transfers (:func:`~.transfer.eps_for`)."""
        rho = None if self.kernels is None else self.kernels.rho_at  # the edit's own kernel
        return eps_for(self.model, self.fit_params, self.eps, rho)

    @cached_property
    def weights(self) -> np.ndarray:
        """W (N,): the projected-solid-angle weights of the clamped fraction."""
        cos = np.clip(self.wi[:, 2], 0.0, None) * np.clip(self.wo[:, 2], 0.0, None)
        return frozen(np.asarray(self._measured.weights, np.float64) * cos)

    @cached_property
    def energy(self) -> float:
        """sum_k W_k |c_k| / s_k over the measured coefficients (with s > 0)."""
        ok = self.valid & (self.s > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(np.sum(np.where(ok, self.weights * np.abs(self.c) / self.s, 0.0)))

    @cached_property
    def residual(self) -> np.ndarray:
        """c - s rho(p_fit) (3, N): the fitted table, kept as the residual the edit adds to;
        unmeasured entries hold c itself (the kernels then output them without reading c)."""
        if self.kernels is not None:
            s_rho = self.kernels.scaled_rho(self, self.fit_params)
            if s_rho is not None:  # 0 where unmeasured, so the residual there is c itself
                return frozen(np.subtract(self.c, s_rho, out=s_rho))
        rho_fit = self.model.evaluate(self.fit_params, self.wi, self.wo).T
        return frozen(np.where(self.valid, self.c - self.s * rho_fit, self.c))

    @cached_property
    def basis_offset(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(basis (K, N), offset (N,) or None where it is per channel): rho = basis x + offset
        at the fitted nonlinear parameters."""
        basis, offset = self.model.linear_basis(self.fit_params, self.wi, self.wo)
        n = self.size
        offset = np.asarray(offset, np.float64)
        off = np.ascontiguousarray(np.broadcast_to(offset, (n,))) if offset.ndim <= 1 else None
        return (frozen(np.asarray(basis, np.float64).reshape(n, -1).T),
                None if off is None else frozen(off))

    @property
    def basis(self) -> np.ndarray:
        """The model's linear basis at the fitted nonlinear parameters, (K, N)."""
        return self.basis_offset[0]

    def prepare(self) -> EditArrays:
        """Compute every fit-dependent array now."""
        _ = self.residual, self.basis_offset, self.weights, self.energy, self.eps_rho
        if self.kernels is not None:
            self.kernels.prepare()
        return self


__all__ = ["EditArrays"]
