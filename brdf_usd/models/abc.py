"""Placeholder until implemented."""

from .ggx import MODEL as _GGX
from .base import Model

MODEL = Model("abc", _GGX.parameters, _GGX.rho, _GGX.basis, _GGX.to_linear, _GGX.from_linear)
