"""Helpers shared by the model tests: reference vectors, directions, published parameters."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from brdf_usd.measured.coordinates import spherical_to_direction


def vector_cases(vectors: Path, model: str) -> list[dict]:
    """The reference cases of ``model`` in ../shared/data/vectors/models.json."""
    cases = json.loads((vectors / "models.json").read_text())["cases"]
    return [c for c in cases if c["model"] == model]


def upper_directions(n: int, seed: int, max_deg: float = 89.0) -> np.ndarray:
    """n random unit directions above the horizon (theta <= max_deg), (n, 3)."""
    rng = np.random.default_rng(seed)
    cos_t = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    return spherical_to_direction(np.arccos(cos_t), rng.uniform(-np.pi, np.pi, n))


def direction(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    return spherical_to_direction(np.radians(theta_deg), np.radians(phi_deg))


#: Löw et al.'s published ABC-microfacet fits of MERL materials (kD, A, B, C, ior), chosen to
#: span the extremes of the 100 fits: largest A (steel), smallest and largest B (orange-paint,
#: red-fabric2), smallest and largest C (white-fabric2, special-walnut-224), ior near 1 and 100.
ABC_PUBLISHED = {
    "gold-metallic-paint": ((0.009164, 0.005649, 0.000424), (1.685630, 1.147257, 0.418757),
                            53.738525, 1.511730, 9.031934),
    "steel": ((0.006151, 0.008683, 0.011281), (5709.654297, 4641.991211, 4419.819824),
              234651.921875, 1.401774, 2.658189),
    "orange-paint": ((0.407889, 0.131526, 0.003770), (0.451945, 0.373510, 0.347662),
                     11.196602, 1.972428, 1.887030),
    "red-fabric2": ((0.116616, 0.012705, 0.002205), (0.586502, 0.141217, 0.134042),
                    8092575.0, 0.084146, 1.976978),
    "white-fabric2": ((0.074490, 0.068798, 0.080224), (0.078094, 0.081885, 0.083064),
                      6166446.0, 0.023514, 2.997413),
    "special-walnut-224": ((0.008121, 0.004822, 0.003478), (0.704096, 0.693490, 0.676845),
                           15.779606, 2.668091, 1.883156),
    "white-fabric": ((0.331064, 0.233945, 0.160661), (3.545784, 3.587269, 3.573341),
                     18457.023438, 0.103981, 1.039433),
    "chrome-steel": ((0.006340, 0.008416, 0.009893), (795.266418, 629.395203, 620.750549),
                     122360.4375, 1.486198, 99.999619),
}


def abc_published(name: str) -> dict:
    """The ABC parameters of Löw et al.'s published fit of MERL material ``name``."""
    kd, a, b, c, ior = ABC_PUBLISHED[name]
    return {"diffuse": kd, "A": a, "B": b, "C": c, "ior": ior}
