"""The transfer formulas of :mod:`brdf_usd.edit.transfer` as numba functions: the one source
that the edit kernels inline and :func:`brdf_usd.edit.transfer.transfer` vectorises (loaded on
first use; :func:`ratio_one`'s Python source is valid numpy, which the ratio transfer runs)."""

from __future__ import annotations

from functools import cache

from numba import njit, vectorize

from ._transfer_codes import ADDITIVE, RATIO

_JIT = dict(cache=True, nogil=True, error_model="numpy", inline="always")


@njit(**_JIT)
def additive_one(c, f, e):
    """``"additive"``: max(min(c, 0), c + (e - f))."""
    return max(c + (e - f), min(c, 0.0))


@njit(**_JIT)
def ratio_one(c, f, e, eps):
    """``"ratio"``: c (e + eps) / (f + eps)."""
    return c * ((e + eps) / (f + eps))


@njit(**_JIT)
def auto_one(c, f, e, es, eps, tau2):
    """``"auto"`` with ``tau2 = tau^2``: e + w (u - e) (module docstring), ``es`` the model at
    the edited lobe with the fit's colours. With ``A = e + eps``, ``B = f + eps``,
    ``K = es + eps`` multiplied through, so one division::

        u B = max(e B + (c - f) A, c A / 2),   w = A K tau2 / (A K tau2 + (A - K)^2)
        T = e + A K tau2 (u B - e B) / (B (A K tau2 + (A - K)^2))
    """
    a = e + eps
    b = f + eps
    if a == b:  # the model does not change here: the measurement as it is
        return c
    if c < 0.0:  # measurement noise below zero has no ratio: additive, floored at c
        return max(c + (e - f), c)
    k = es + eps
    eb = e * b
    ub = max(eb + (c - f) * a, 0.5 * c * a)
    akt = a * k * tau2
    d = a - k
    return e + akt * (ub - eb) / (b * (akt + d * d))


@njit(**_JIT)
def transfer_one(kind, c, f, e, es, eps, tau):
    """The transferred coefficient (module docstring) for one channel of one sample."""
    if kind == ADDITIVE:
        return additive_one(c, f, e)
    if kind == RATIO:
        return ratio_one(c, f, e, eps)
    return auto_one(c, f, e, es, eps, tau * tau)


def _transfer(kind, c, f, e, es, eps, tau):
    return transfer_one(kind, c, f, e, es, eps, tau)


@cache
def transfer_ufunc():
    """:func:`transfer_one` as a numpy ufunc, built on first use: numba builds a ufunc with a
    signature when it is declared (0.15 s, even from its cache), which every process that
    imports the kernels for an edit paid for the numpy path it does not use."""
    return vectorize(["float64(int64, float64, float64, float64, float64, float64, float64)"],
                     cache=True)(_transfer)
