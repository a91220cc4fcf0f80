"""Point-pair features, the pair table and voting (no ROS)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp_common.core.se3 import Pose
from regrasp_perception.core.model import ObjectTemplate
from regrasp_perception.core.ppf import (
    PairTable,
    PpfQuantisation,
    align_to_x,
    feature_keys,
    pair_alpha,
    pair_features,
    scene_pair_keys,
    vote,
)


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_features_are_invariant_under_rigid_transforms(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p1, p2 = rng.normal(size=(20, 3)) * 0.05, rng.normal(size=(20, 3)) * 0.05
    n1, n2 = _unit(rng, 20), _unit(rng, 20)
    rot = Rotation.random(random_state=seed % 2**32)
    t = rng.normal(size=3)
    before = pair_features(p1, n1, p2, n2)
    after = pair_features(rot.apply(p1) + t, rot.apply(n1), rot.apply(p2) + t, rot.apply(n2))
    np.testing.assert_allclose(after, before, atol=1e-9)
    assert np.all(before[:, 1:] >= 0) and np.all(before[:, 1:] <= np.pi)


def test_align_to_x_moves_point_to_origin_and_normal_to_x() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3))
    normals = np.vstack([_unit(rng, 47), [[1.0, 0, 0], [-1.0, 0, 0], [-1.0, 1e-9, 0]]])
    t = align_to_x(points, normals)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", t[:, :3, :3], points) + t[:, :3, 3], 0.0, atol=1e-9)
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", t[:, :3, :3], n), np.tile([1.0, 0, 0], (50, 1)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(t[:, :3, :3]), 1.0, atol=1e-9)


def test_one_matched_pair_gives_the_true_pose() -> None:
    rng = np.random.default_rng(1)
    m = rng.normal(size=(2, 3)) * 0.05
    mn = _unit(rng, 2)
    true = Pose(rng.normal(size=3), Rotation.random(random_state=2).as_quat())
    s, sn = true.transform_points(m), true.rotation.apply(mn)
    tm, ts = align_to_x(m[:1], mn[:1]), align_to_x(s[:1], sn[:1])
    theta = pair_alpha(tm, m[1:]) - pair_alpha(ts, s[1:])
    rx = np.eye(4)
    rx[1:3, 1:3] = Rotation.from_rotvec([-theta[0], 0, 0]).as_matrix()[1:3, 1:3]
    pose = np.linalg.inv(ts[0]) @ rx @ tm[0]
    np.testing.assert_allclose(pose, true.matrix(), atol=1e-9)


def test_bucket_cap_keeps_genuine_pairs(templates: dict[str, ObjectTemplate]) -> None:
    tpl = templates["box"]
    q = tpl.table.quantisation
    full = PairTable.build(tpl.points[:300], tpl.normals[:300], q)
    capped = PairTable.build(tpl.points[:300], tpl.normals[:300], q, max_bucket=10, rng=np.random.default_rng(0))
    assert len(capped) < len(full)
    _, counts = np.unique(capped.keys, return_counts=True)
    assert counts.max() <= 10
    assert np.all(np.diff(capped.keys) >= 0)
    assert set(np.unique(capped.keys)) == set(np.unique(full.keys))  # every key survives
    # each kept entry's key is the key of some pair starting at its reference
    pick = np.random.default_rng(1).choice(len(capped), 50, replace=False)
    for index in pick:
        r = capped.reference[index]
        keys, valid = feature_keys(pair_features(np.repeat(tpl.points[r:r + 1], 300, 0),
                                                 np.repeat(tpl.normals[r:r + 1], 300, 0),
                                                 tpl.points[:300], tpl.normals[:300]), q)
        assert capped.keys[index] in keys[valid]


def test_voting_on_the_model_itself_finds_its_pose(templates: dict[str, ObjectTemplate]) -> None:
    tpl = templates["mug"]
    true = Pose(np.array([0.6, 0.1, 0.0]), Rotation.from_euler("z", 1.1).as_quat())
    rng = np.random.default_rng(4)
    visible = tpl.points[:, 0] + tpl.points[:, 1] > -0.01  # one side only, as a camera would see it
    scene_p = true.transform_points(tpl.points[visible]) + rng.normal(0, 0.0005, (int(visible.sum()), 3))
    scene_n = true.rotation.apply(tpl.normals[visible])
    refs = rng.choice(scene_p.shape[0], 30, replace=False)
    candidates = vote(tpl.table, tpl.points, tpl.normals, scene_p, scene_n, refs, peaks=1)
    best = candidates.poses[np.argmax(candidates.votes[:, 0]), 0]
    assert np.linalg.norm(best[:3, 3] - true.position) < 0.01
    assert Pose.from_matrix(best).rotation_distance(true) < np.radians(15)


def test_quantisation_validates() -> None:
    for bad in ({"distance_step": 0.0}, {"angle_bins": 1}, {"alpha_bins": 2}, {"max_distance": 0.001}):
        try:
            PpfQuantisation(**bad)  # type: ignore[arg-type]
        except ValueError:
            continue
        raise AssertionError(f"{bad} accepted")


def test_scene_pair_keys_equal_the_feature_keys() -> None:
    rng = np.random.default_rng(21)
    q = PpfQuantisation(distance_step=0.006, angle_bins=15, max_distance=0.15)
    p1, p2 = rng.uniform(-0.08, 0.08, (20000, 3)), rng.uniform(-0.08, 0.08, (20000, 3))
    p2[:10] = p1[:10]  # coincident points are no feature
    n1, n2 = _unit(rng, 20000), _unit(rng, 20000)
    n2[10:20] = n1[10:20]  # parallel normals: the last angle bin
    n2[20:30] = -n1[20:30]
    expected, expected_valid = feature_keys(pair_features(p1, n1, p2, n2), q)
    keys, valid = scene_pair_keys(p1, n1, p2, n2, q)
    np.testing.assert_array_equal(valid, expected_valid)
    assert not valid[:10].any() and valid[10:].sum() > 10000
    np.testing.assert_array_equal(keys[valid], expected[valid])


def _vote_by_definition(table: PairTable, model_p: np.ndarray, model_n: np.ndarray, scene_p: np.ndarray,
                        scene_n: np.ndarray, refs: np.ndarray, peaks: int) -> tuple[np.ndarray, np.ndarray]:
    """Votes (R, peaks) and peak cells (R, peaks) of a plain, per-reference accumulator:
    theta_bin = floor(mod(alpha_m - alpha_s + pi, 2 pi) / (2 pi) * bins)."""
    q, m = table.quantisation, model_p.shape[0]
    aligned = align_to_x(scene_p[refs], scene_n[refs])
    votes, cells = np.zeros((refs.size, peaks)), np.zeros((refs.size, peaks), dtype=np.int64)
    for k, r in enumerate(refs):
        others = np.flatnonzero(np.arange(scene_p.shape[0]) != r)
        keys, valid = feature_keys(pair_features(np.repeat(scene_p[r:r + 1], others.size, 0),
                                                 np.repeat(scene_n[r:r + 1], others.size, 0),
                                                 scene_p[others], scene_n[others]), q)
        acc = np.zeros(m * q.alpha_bins, dtype=np.int64)
        alpha_s = pair_alpha(np.repeat(aligned[k:k + 1], others.size, 0), scene_p[others])
        for key, a_s in zip(keys[valid], alpha_s[valid]):
            lo, hi = np.searchsorted(table.keys, key, "left"), np.searchsorted(table.keys, key, "right")
            theta = table.alpha[lo:hi].astype(np.float64) - a_s
            bins = np.floor(np.mod(theta + np.pi, 2 * np.pi) / (2 * np.pi) * q.alpha_bins).astype(np.int64)
            np.add.at(acc, table.reference[lo:hi].astype(np.int64) * q.alpha_bins + bins % q.alpha_bins, 1)
        for p in range(peaks):
            cells[k, p] = int(np.argmax(acc))
            votes[k, p] = acc[cells[k, p]]
            acc[cells[k, p]] = -1
    return votes, cells


def test_vote_counts_as_the_plain_accumulator(templates: dict[str, ObjectTemplate]) -> None:
    """The vectorised voting (angles in bin units, one lookup wrap, chunks of references,
    segments) gives the votes and peaks of the definition, and the poses of those peaks."""
    tpl = templates["box"]
    true = Pose(np.array([0.6, -0.1, 0.0]), Rotation.from_euler("z", -0.7).as_quat())
    rng = np.random.default_rng(8)
    visible = tpl.points @ np.array([0.5, 0.6, 0.6]) > -0.01
    scene_p = true.transform_points(tpl.points[visible]) + rng.normal(0, 0.0005, (int(visible.sum()), 3))
    scene_n = true.rotation.apply(tpl.normals[visible])
    refs = rng.choice(scene_p.shape[0], 5, replace=False)
    expected_votes, expected_cells = _vote_by_definition(tpl.table, tpl.points, tpl.normals, scene_p, scene_n,
                                                         refs, peaks=2)
    for chunk in (1, 2, 16):
        candidates = vote(tpl.table, tpl.points, tpl.normals, scene_p, scene_n, refs, peaks=2, chunk=chunk)
        np.testing.assert_array_equal(candidates.votes, expected_votes)
    # the same references as two stacked scenes (segments): the second copy votes the same
    n = scene_p.shape[0]
    stacked_p, stacked_n = np.concatenate([scene_p, scene_p]), np.concatenate([scene_n, scene_n])
    segments = np.array([[0, n]] * refs.size + [[n, 2 * n]] * refs.size)
    both = vote(tpl.table, tpl.points, tpl.normals, stacked_p, stacked_n, np.concatenate([refs, refs + n]),
                peaks=2, segments=segments)
    np.testing.assert_array_equal(both.votes, np.concatenate([expected_votes, expected_votes]))
    np.testing.assert_allclose(both.poses[:refs.size], both.poses[refs.size:], atol=1e-12)
    model_ref, theta_idx = np.divmod(expected_cells, tpl.table.quantisation.alpha_bins)
    theta = -np.pi + (theta_idx + 0.5) * (2 * np.pi / tpl.table.quantisation.alpha_bins)
    for k in range(refs.size):  # the pose of peak 0 is T_g(s_r)^-1 Rx(-theta) T_g(m_r)
        rx = np.eye(4)
        rx[1:3, 1:3] = Rotation.from_euler("x", -theta[k, 0]).as_matrix()[1:3, 1:3]
        ts = align_to_x(scene_p[refs[k:k + 1]], scene_n[refs[k:k + 1]])[0]
        tm = align_to_x(tpl.points[model_ref[k, 0]:model_ref[k, 0] + 1],
                        tpl.normals[model_ref[k, 0]:model_ref[k, 0] + 1])[0]
        np.testing.assert_allclose(both.poses[k, 0], np.linalg.inv(ts) @ rx @ tm, atol=1e-9)
