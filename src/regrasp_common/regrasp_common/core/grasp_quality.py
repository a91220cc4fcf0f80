"""Ferrari-Canny grasp quality (epsilon metric) of a set of frictional contacts.

Each contact's Coulomb cone is replaced by ``num_edges`` unit forces on its boundary,
``f_ij = (n_i + mu t_ij) / |n_i + mu t_ij|`` (n_i the inward normal, t_ij unit tangents
evenly spaced in angle), with wrench ``w_ij = (f_ij, (p_i - c) x f_ij / torque_scale)``.
Dividing torques by the object radius makes the six coordinates commensurate [N].

* ``L1``: the grasp wrench space is ``ConvexHull(union of w_ij)``, the wrenches reachable
  with contact forces whose magnitudes sum to at most 1.
* ``Linf``: each contact independently applies at most a unit force; the space is the
  Minkowski sum over contacts of ``ConvexHull({0} u {w_ij}_j)``. Its hull is taken over
  all ``(num_edges + 1) ** M`` sums of one point per contact, so the cost grows
  exponentially with M; more than ``LINF_MAX_POINTS`` sums raise ``InvalidInputError``.

The grasp is force closure when the origin is strictly inside the space, and epsilon is
then the radius of the largest origin-centred ball inside it: the smallest distance from
the origin to a facet plane (``-offset`` of qhull's unit-normal facet equations). When
the wrenches do not span all six dimensions (fewer than two contacts, all contacts on a
line, frictionless contacts on a sphere, ...) qhull cannot build a 6-D hull, the origin
cannot be interior, and the result is no force closure with epsilon 0.

Point contacts with friction exert no torque about their normal. Two antipodal point
contacts therefore cannot resist a torque about the line joining them, which is not
force closure in 3-D; a soft-finger model (``torsional_friction`` > 0: a torque about the
normal up to ``torsional_friction`` times the normal force [m]) adds it.

Discretising the cone makes epsilon depend slightly on how the edges are turned about
each normal (the tangent basis is a fixed function of the normal), so rotating a whole
grasp changes epsilon by at most about ``1 - cos(pi / num_edges)`` of its friction part.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from regrasp_common.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)

LINF_MAX_POINTS = 200_000
"""Most Minkowski-sum points the ``Linf`` metric will hull (e.g. 8 edges, 5 contacts)."""

_INTERIOR_TOLERANCE = 1e-10
"""Distances from the origin to a facet below this count as on the boundary."""


@dataclass(frozen=True)
class GraspQuality:
    """The Ferrari-Canny quality of a grasp."""

    force_closure: bool
    """Whether the contacts can resist every wrench (origin strictly inside the hull)."""
    epsilon: float
    """Radius of the largest origin-centred ball in the grasp wrench space (0 without
    force closure); forces in units of the contact force bound, torques / torque_scale."""
    num_contacts: int
    """Number of contacts M."""
    metric: str
    """``L1`` or ``Linf``."""


def tangent_basis(normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit tangents (M, 3) each, orthogonal to the unit normals (M, 3) and each other."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def contact_wrenches(points: ArrayLike, normals: ArrayLike, *, center: ArrayLike, mu: float,
                     torque_scale: float, num_edges: int = 8,
                     torsional_friction: float = 0.0) -> FloatArray:
    """Edge wrenches of the linearised cones, shape (M, E, 6) (E = num_edges, doubled
    with torsional friction).

    Args:
        points: contact points (M, 3) [m].
        normals: unit normals (M, 3) pointing into the object (the pushing direction).
        center: torque reference, usually the centre of mass (3,) [m].
        mu: Coulomb friction coefficient (>= 0).
        torque_scale: length dividing the torques [m], usually the object radius.
        num_edges: edges per cone (>= 3).
        torsional_friction: soft-finger torsion coefficient [m] (0: point contacts).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(center, dtype=np.float64).reshape(-1)
    if p.shape != n.shape or c.shape != (3,):
        raise InvalidInputError(f"points {p.shape} and normals {n.shape} must match, center must be (3,)")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n)) and np.all(np.isfinite(c))):
        raise InvalidInputError("contact points, normals and center must be finite")
    if not (mu >= 0.0 and torque_scale > 0.0 and num_edges >= 3 and torsional_friction >= 0.0):
        raise InvalidInputError(
            f"need mu >= 0, torque_scale > 0, num_edges >= 3, torsional_friction >= 0; got "
            f"{mu}, {torque_scale}, {num_edges}, {torsional_friction}")
    norms = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(norms < 1e-9):
        raise InvalidInputError("contact normals must be non-zero")
    n = n / norms
    t1, t2 = tangent_basis(n)
    angles = 2.0 * np.pi * np.arange(num_edges) / num_edges
    tangents = (np.cos(angles)[None, :, None] * t1[:, None, :]
                + np.sin(angles)[None, :, None] * t2[:, None, :])
    forces = n[:, None, :] + mu * tangents
    forces /= np.linalg.norm(forces, axis=-1, keepdims=True)
    torques = np.cross((p - c)[:, None, :], forces) / torque_scale
    wrenches = np.concatenate([forces, torques], axis=-1)
    if torsional_friction > 0.0:
        normal_force = np.sum(forces * n[:, None, :], axis=-1, keepdims=True)
        spin = torsional_friction * normal_force * n[:, None, :] / torque_scale
        spin_wrench = np.concatenate([np.zeros_like(forces), spin], axis=-1)
        wrenches = np.concatenate([wrenches + spin_wrench, wrenches - spin_wrench], axis=1)
    return np.asarray(wrenches)


def _hull_epsilon(points: FloatArray) -> float:
    """Smallest origin-to-facet distance of the hull of points (K, 6); 0 if the origin
    is not strictly inside or the hull is degenerate."""
    if len(points) < 7 or np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-9) < 6:
        return 0.0
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError) as error:
        logger.debug("degenerate wrench space: %s", error)
        return 0.0
    distance = float(np.min(-hull.equations[:, -1]))
    return distance if distance > _INTERIOR_TOLERANCE else 0.0


def ferrari_canny(points: ArrayLike, normals: ArrayLike, *, center: ArrayLike, mu: float,
                  torque_scale: float, num_edges: int = 8, metric: Literal["L1", "Linf"] = "L1",
                  torsional_friction: float = 0.0) -> GraspQuality:
    """Ferrari-Canny epsilon of the contacts (arguments as in ``contact_wrenches``).

    Returns a ``GraspQuality``; degenerate grasps (no contacts, wrenches spanning fewer
    than six dimensions) give ``force_closure=False, epsilon=0``.
    """
    if metric not in ("L1", "Linf"):
        raise InvalidInputError(f"metric must be 'L1' or 'Linf', got {metric!r}")
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = len(p)
    if m == 0:
        return GraspQuality(force_closure=False, epsilon=0.0, num_contacts=0, metric=metric)
    wrenches = contact_wrenches(p, normals, center=center, mu=mu, torque_scale=torque_scale,
                                num_edges=num_edges, torsional_friction=torsional_friction)
    if metric == "L1":
        cloud = wrenches.reshape(-1, 6)
    else:
        per_contact = np.concatenate([np.zeros((m, 1, 6)), wrenches], axis=1)
        count = per_contact.shape[1] ** m
        if count > LINF_MAX_POINTS:
            raise InvalidInputError(
                f"Linf needs {count} Minkowski-sum points for {m} contacts (cap {LINF_MAX_POINTS}); use L1")
        cloud = np.zeros((1, 6))
        for contact in per_contact:
            cloud = (cloud[:, None, :] + contact[None, :, :]).reshape(-1, 6)
            if len(cloud) > 64:
                cloud = _hull_vertices(cloud)
    epsilon = _hull_epsilon(cloud)
    return GraspQuality(force_closure=epsilon > 0.0, epsilon=epsilon, num_contacts=m, metric=metric)


def _hull_vertices(points: FloatArray) -> FloatArray:
    """Vertices of the hull of points (K, 6), or the points themselves if degenerate."""
    try:
        return np.asarray(points[ConvexHull(points).vertices])
    except (QhullError, ValueError):
        return points
