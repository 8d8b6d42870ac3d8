"""Placeholder until implemented."""

from .ggx import MODEL as _GGX
from .base import Model

MODEL = Model("ashikhmin_shirley", _GGX.parameters, _GGX.rho, _GGX.basis, _GGX.to_linear, _GGX.from_linear)
