"""Direction conversions in the local shading frame (normal = +z, directions point away).

Rusinkiewicz half/difference angles as MERL's reader defines them: h = normalize(wi + wo),
d = Ry(-theta_h) Rz(-phi_h) wi, so wi = Rz(phi_h) Ry(theta_h) d. All functions broadcast over
leading dimensions.
"""

from __future__ import annotations

import numpy as np


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (zero vectors give NaN)."""
    v = np.asarray(v, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def spherical_to_direction(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 3) from polar angle ``theta`` and azimuth ``phi``."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, np.float64), np.asarray(phi, np.float64))
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def direction_to_spherical(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polar angle in [0, pi] and azimuth in (-pi, pi] of unit vectors (..., 3)."""
    w = np.asarray(w, np.float64)
    theta = np.arccos(np.clip(w[..., 2], -1.0, 1.0))
    phi = np.arctan2(w[..., 1], w[..., 0])
    return theta, phi


def _rotate_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([c * x - s * y, s * x + c * y, z], axis=-1)


def _rotate_y(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def half_diff_from_directions(
    wi: np.ndarray, wo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta_h, phi_h, theta_d, phi_d) of direction pairs, as MERL's BRDFRead.cpp computes them.

    phi_d is in (-pi, pi]; fold it with :func:`fold_phi_d` for isotropic tables.
    """
    wi = np.asarray(wi, np.float64)
    wo = np.asarray(wo, np.float64)
    h = normalize(wi + wo)
    theta_h, phi_h = direction_to_spherical(h)
    d = _rotate_y(_rotate_z(wi, -phi_h), -theta_h)
    theta_d, phi_d = direction_to_spherical(d)
    return theta_h, phi_h, theta_d, phi_d


def directions_from_half_diff(
    theta_h: np.ndarray, phi_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Direction pairs (wi, wo) from half/difference angles (inverse of the above)."""
    d = spherical_to_direction(theta_d, phi_d)
    h = spherical_to_direction(theta_h, phi_h)
    wi = _rotate_z(_rotate_y(d, np.asarray(theta_h, np.float64)), np.asarray(phi_h, np.float64))
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def fold_phi_d(phi_d: np.ndarray) -> np.ndarray:
    """phi_d folded into [0, pi) by reciprocity (phi_d and phi_d + pi are the same sample)."""
    return np.mod(phi_d, np.pi)
