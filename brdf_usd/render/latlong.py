"""The lat-long parameterisation of the sphere of directions, shared by the preview scene
(:mod:`.scene`: environment lights) and the environment maps (:mod:`.environment`: the studio):
u = 0.5 is -z (the part of the map the camera sees behind the sphere), v = 0 is +y."""

from __future__ import annotations

import numpy as np


def latlong_directions(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World directions of lat-long image coordinates u, v in [0, 1] (v = 0 at the top, +y).

    u = 0.5 is -z, the part of the map the camera sees behind the sphere.
    """
    theta = np.pi * np.asarray(v, np.float64)
    phi = 2.0 * np.pi * (np.asarray(u, np.float64) - 0.5)
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), -st * np.cos(phi)], axis=-1)
