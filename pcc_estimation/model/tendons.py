"""Tendon maps of PCC segments (conventions.md, "Tendons"; seed section VII).

Tendon j of a segment runs at radius ``r_j`` from the backbone at angle ``psi_j`` in the
segment base frame's xy-plane; under PCC its length is ``l_j = L - r_j (dx cos psi_j + dy sin
psi_j)``, linear in ``q``: ``l = L + B q``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_TENDON_ANGLES_DEG",
    "q_from_tendon_lengths",
    "tendon_lengths",
    "tendon_matrix",
    "tendon_matrix_of",
]

Array = NDArray[np.float64]

#: Three tendons at 120 degrees, the seed's layout and the default where none is declared, deg.
DEFAULT_TENDON_ANGLES_DEG = (0.0, 120.0, 240.0)


def tendon_matrix(radius: ArrayLike, angles: ArrayLike) -> Array:
    """Linear map ``dl = -r [cos psi_j, sin psi_j] q`` of a segment's tendons.

    Parameters
    ----------
    radius : array_like, shape (m,) or scalar
        Distance of each tendon from the backbone, m.
    angles : array_like, shape (m,)
        Tendon angles ``psi_j`` in the segment base frame's xy-plane, rad.

    Returns
    -------
    ndarray, shape (m, 2)
        ``B`` with ``l = L + B q``, m/rad.
    """
    angles = np.asarray(angles, dtype=float)
    r = np.broadcast_to(np.asarray(radius, dtype=float), angles.shape)
    return -r[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def tendon_lengths(q: ArrayLike, length: ArrayLike, radius: ArrayLike, angles: ArrayLike) -> Array:
    """Tendon lengths of one segment, ``l_j = L - r (dx cos psi_j + dy sin psi_j)``.

    Parameters
    ----------
    q : array_like, shape (..., 2)
        rad.
    length : array_like, shape (...) or scalar
        Backbone length L, m.
    radius, angles
        See :func:`tendon_matrix`.

    Returns
    -------
    ndarray, shape (..., m)
        m.
    """
    B = tendon_matrix(radius, angles)
    q = np.asarray(q, dtype=float)
    return np.asarray(length, dtype=float)[..., None] + q @ B.T


def q_from_tendon_lengths(
    lengths: ArrayLike, radius: ArrayLike, angles: ArrayLike, length: ArrayLike | None = None
) -> tuple[Array, Array]:
    """Least-squares inverse of :func:`tendon_lengths` (the map ``q = f(l)`` of seed sec. VII).

    Parameters
    ----------
    lengths : array_like, shape (..., m)
        Measured tendon lengths, m.
    radius, angles
        See :func:`tendon_matrix`.
    length : array_like, optional
        Known backbone length L, m. If omitted, L is estimated with q (needs m >= 3).

    Returns
    -------
    q : ndarray, shape (..., 2)
        rad.
    L : ndarray, shape (...)
        Backbone length used or estimated, m.
    """
    lengths = np.asarray(lengths, dtype=float)
    B = tendon_matrix(radius, angles)
    m = B.shape[0]
    if length is None:
        if m < 3:
            raise ValueError(f"estimating L and q needs at least 3 tendons, got {m}")
        A = np.hstack([np.ones((m, 1)), B])
        sol = lengths @ np.linalg.pinv(A).T
        return sol[..., 1:], sol[..., 0]
    L = np.asarray(length, dtype=float)
    q = (lengths - L[..., None]) @ np.linalg.pinv(B).T
    return q, np.broadcast_to(L, q.shape[:-1]).copy()


def tendon_matrix_of(tendons: Iterable[Any]) -> Array:
    """:func:`tendon_matrix` of declared tendons (objects with ``radius``, m, and ``angle_deg``,
    as ``meta.json``'s ``tendons`` entries), shape (m, 2), m/rad."""
    tendons = list(tendons)
    return tendon_matrix([t.radius for t in tendons], np.radians([t.angle_deg for t in tendons]))
