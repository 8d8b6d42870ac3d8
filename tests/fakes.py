"""The one fake measured BRDF of the fit, edit and transfer tests, and helpers around it."""

from __future__ import annotations

import math

import numpy as np

from brdf_usd.fit import Fit
from brdf_usd.measured.base import MeasuredBrdf

#: One direction pair at normal incidence, wi = wo = n, (1, 3).
NORMAL = np.array([[0.0, 0.0, 1.0]])


class TableBrdf(MeasuredBrdf):
    """A minimal format of the protocol: explicit direction pairs, per-sample factors (N, 3)
    or (N, 1), per-sample weights (N,)."""

    format = "table"
    extensions = (".table",)

    def __init__(self, wi, wo, coefficients, valid, factors, weights=None):
        self._wi = np.asarray(wi, float)
        self._wo = np.asarray(wo, float)
        self._c = np.array(coefficients, float)
        self._c.flags.writeable = False
        self._v = np.broadcast_to(np.asarray(valid, bool), self._c.shape).copy()
        self._s = np.asarray(factors, float)
        self._w = np.ones(len(self._c)) if weights is None else np.asarray(weights, float)

    @classmethod
    def from_rho(cls, wi, wo, rho, weights, valid, factor=2.0):
        """The table of BRDF values ``rho`` (N, 3) under one linear factor: ``c = factor * rho``
        where valid, -1 (a value no fit may use) where not."""
        valid = np.asarray(valid, bool)
        c = np.where(valid, np.asarray(rho, float) * factor, -1.0)
        return cls(wi, wo, c, valid, np.full((len(c), 1), float(factor)), weights)

    @classmethod
    def sniff(cls, head):
        return False

    @classmethod
    def read(cls, path):
        raise NotImplementedError

    def to_bytes(self):
        return self._c.tobytes() + self._v.tobytes()

    @property
    def coefficients(self):
        return self._c

    @property
    def valid(self):
        return self._v

    @property
    def factors(self):
        return self._s

    def _directions(self):
        return self._wi.copy(), self._wo.copy()

    def _weights(self):
        return self._w.copy()

    def replace(self, coefficients, *, merged=False):
        c = np.where(self._v, np.asarray(coefficients, float), self._c)
        return TableBrdf(self._wi, self._wo, c, self._v, self._s, self._w)

    def evaluate(self, wi, wo, interpolation="linear"):
        raise NotImplementedError


def make_fit(model: str, params: dict) -> Fit:
    """A fit as brdf_usd.fit() returns it, built directly (errors and timings are not used)."""
    return Fit(model=model, metric="log", params=dict(params), errors={}, samples=0, seconds=0.0)


def ggx_at_normal(diffuse, specular, roughness):
    """GGX at wi = wo = n, by hand: cos_h = cos_d = 1, G1 = 1, F = F0,
    D = 1 / (pi alpha^2), rho = diffuse / pi + F0 / (4 pi alpha^2), alpha = roughness^2."""
    alpha = roughness**2
    return np.asarray(diffuse) / math.pi + np.asarray(specular) / (4 * math.pi * alpha**2)
