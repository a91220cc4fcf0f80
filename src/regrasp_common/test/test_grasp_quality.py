"""Ferrari-Canny epsilon: force closure cases, monotonicity, invariance (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.grasp_quality import contact_wrenches, ferrari_canny

R = 0.05
CENTER = np.zeros(3)


def _on_sphere(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contacts on a sphere of radius R at unit directions; normals push inward."""
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return R * d, -d


def _tripod() -> tuple[np.ndarray, np.ndarray]:
    a = 2.0 * np.pi * np.arange(3) / 3.0
    return _on_sphere(np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1))


def test_two_antipodal_point_contacts_are_not_force_closure() -> None:
    """Two point contacts with friction exert no torque about the line joining them
    (every edge force passes through that line), so the wrenches span only 5 dimensions
    and no torque about it can be resisted: not force closure in 3-D, with any mu.
    The claim "two antipodal frictional contacts give force closure" holds for soft
    fingers, which can also exert a torsional moment about the normal (next test)."""
    points, normals = _on_sphere(np.array([[1.0, 0, 0], [-1.0, 0, 0]]))
    for metric in ("L1", "Linf"):
        q = ferrari_canny(points, normals, center=CENTER, mu=0.8, torque_scale=R, metric=metric)
        assert not q.force_closure and q.epsilon == 0.0 and q.num_contacts == 2


def test_two_antipodal_soft_finger_contacts_are_force_closure() -> None:
    points, normals = _on_sphere(np.array([[1.0, 0, 0], [-1.0, 0, 0]]))
    for metric in ("L1", "Linf"):
        q = ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R, metric=metric,
                          torsional_friction=0.005)
        assert q.force_closure and q.epsilon > 0.0 and q.metric == metric


def test_three_point_contacts_around_a_sphere_are_force_closure() -> None:
    points, normals = _tripod()
    q = ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R)
    assert q.force_closure and q.epsilon > 0.05
    linf = ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R, metric="Linf")
    assert linf.force_closure and linf.epsilon >= q.epsilon


def test_frictionless_or_single_contacts_are_not_force_closure() -> None:
    points, normals = _tripod()
    assert not ferrari_canny(points, normals, center=CENTER, mu=0.0, torque_scale=R).force_closure
    single = ferrari_canny(points[:1], normals[:1], center=CENTER, mu=1.0, torque_scale=R)
    assert not single.force_closure and single.epsilon == 0.0
    empty = ferrari_canny(np.zeros((0, 3)), np.zeros((0, 3)), center=CENTER, mu=1.0, torque_scale=R)
    assert not empty.force_closure and empty.num_contacts == 0
    same_side, n = _on_sphere(np.array([[1.0, 0, 0], [1.0, 0.1, 0], [1.0, 0, 0.1]]))
    assert not ferrari_canny(same_side, n, center=CENTER, mu=0.3, torque_scale=R).force_closure


def test_epsilon_increases_with_mu() -> None:
    points, normals = _tripod()
    for metric in ("L1", "Linf"):
        eps = [ferrari_canny(points, normals, center=CENTER, mu=mu, torque_scale=R, metric=metric).epsilon
               for mu in (0.1, 0.2, 0.4, 0.6, 0.8, 1.0)]
        assert all(b > a for a, b in zip(eps, eps[1:])), eps


def test_epsilon_invariant_to_translation_exactly_and_rotation_up_to_discretisation() -> None:
    """Translating the grasp and its centre leaves the wrenches unchanged. Rotating it
    turns each discretised cone about its normal (the tangent basis is a fixed function
    of the normal), which changes epsilon by at most about 1 - cos(pi / num_edges) of
    the friction part; with more edges the change shrinks."""
    points, normals = _on_sphere(np.array([[1.0, 0, 0], [-0.5, 0.8, 0.1], [-0.5, -0.7, 0.3], [0.1, 0, -1]]))
    shift = np.array([0.3, -0.2, 0.5])
    base = ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R)
    moved = ferrari_canny(points + shift, normals, center=CENTER + shift, mu=0.5, torque_scale=R)
    assert moved.epsilon == pytest.approx(base.epsilon, rel=1e-9)
    rotations = Rotation.random(5, random_state=np.random.default_rng(7))
    for num_edges, tolerance in ((8, 1.0 - np.cos(np.pi / 8)), (32, 1.0 - np.cos(np.pi / 32))):
        ref = ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R, num_edges=num_edges)
        for rotation in rotations:
            q = ferrari_canny(rotation.apply(points), rotation.apply(normals), center=CENTER,
                              mu=0.5, torque_scale=R, num_edges=num_edges)
            assert q.force_closure
            assert abs(q.epsilon - ref.epsilon) <= tolerance * ref.epsilon


def test_wrench_shapes_and_units() -> None:
    points, normals = _tripod()
    w = contact_wrenches(points, normals, center=CENTER, mu=0.5, torque_scale=R, num_edges=6)
    assert w.shape == (3, 6, 6)
    assert np.allclose(np.linalg.norm(w[..., :3], axis=-1), 1.0)
    # Friction cone half-angle atan(mu): every edge makes it with the normal.
    cos = np.einsum("mej,mj->me", w[..., :3], normals)
    assert np.allclose(cos, 1.0 / np.sqrt(1.0 + 0.25))
    soft = contact_wrenches(points, normals, center=CENTER, mu=0.5, torque_scale=R, num_edges=6,
                            torsional_friction=0.01)
    assert soft.shape == (3, 12, 6)


def test_bad_inputs_raise() -> None:
    points, normals = _tripod()
    with pytest.raises(InvalidInputError):
        ferrari_canny(points, normals[:2], center=CENTER, mu=0.5, torque_scale=R)
    with pytest.raises(InvalidInputError):
        ferrari_canny(points, normals, center=CENTER, mu=-0.1, torque_scale=R)
    with pytest.raises(InvalidInputError):
        ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=0.0)
    with pytest.raises(InvalidInputError):
        ferrari_canny(points, normals, center=CENTER, mu=0.5, torque_scale=R, metric="L2")  # type: ignore[arg-type]
    many, n = _on_sphere(np.random.default_rng(0).normal(size=(8, 3)))
    with pytest.raises(InvalidInputError):
        ferrari_canny(many, n, center=CENTER, mu=0.5, torque_scale=R, metric="Linf")


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(0, 6), mu=st.floats(0.0, 1.5))
def test_random_grasps_are_well_formed(seed: int, count: int, mu: float) -> None:
    """Any contacts give a finite epsilon in [0, 1], zero exactly without force closure,
    unchanged when the contacts are reordered."""
    rng = np.random.default_rng(seed)
    points, normals = _on_sphere(rng.normal(size=(count, 3)) + 1e-9)
    q = ferrari_canny(points, normals, center=CENTER, mu=mu, torque_scale=R)
    assert np.isfinite(q.epsilon) and 0.0 <= q.epsilon <= 1.0
    assert q.force_closure == (q.epsilon > 0.0)
    order = rng.permutation(count)
    again = ferrari_canny(points[order], normals[order], center=CENTER, mu=mu, torque_scale=R)
    assert again.epsilon == pytest.approx(q.epsilon, rel=1e-6, abs=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mu=st.floats(0.05, 1.0))
def test_adding_a_contact_keeps_closure_and_l1_epsilon(seed: int, mu: float) -> None:
    """The L1 space of a superset of contacts contains the subset's, so closure is kept
    and epsilon does not drop."""
    rng = np.random.default_rng(seed)
    points, normals = _on_sphere(rng.normal(size=(5, 3)))
    sub = ferrari_canny(points[:4], normals[:4], center=CENTER, mu=mu, torque_scale=R)
    full = ferrari_canny(points, normals, center=CENTER, mu=mu, torque_scale=R)
    assert full.epsilon >= sub.epsilon - 1e-12
    assert full.force_closure or not sub.force_closure
