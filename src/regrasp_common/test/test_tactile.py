"""Pads and the tactile observation model (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.robot_model import FINGER_NAMES, build_robot_model
from regrasp_common.core.tactile import ObservationModel, build_hand_pads, pad_poses


@pytest.fixture(scope="module")
def model():
    return build_robot_model()


def test_pads_cover_every_hand_link_and_point_into_the_grasp(model) -> None:
    kin = Kinematics(model)
    pads = build_hand_pads(model)
    assert pads.links == model.hand_links and pads.offsets.shape == (14, 3)
    q = np.zeros((1, model.num_joints))
    positions, normals = pad_poses(kin, q, pads)
    palm = kin.link_poses(q, ["hand_palm"])[0, 0]
    # At zero finger angles the finger pads face the thumb side and the thumb pads the fingers:
    # thumb pads along the palm's +x, finger pads along -x turned by the finger's splay yaw.
    in_palm = normals[0] @ palm[:3, :3]
    for row, link in enumerate(pads.links):
        finger = link.rsplit("_link_", 1)[0]
        if finger == "thumb":
            expected = np.array([1.0, 0.0, 0.0])
        else:
            yaw = model.hand.finger_yaw(FINGER_NAMES.index(finger))
            expected = np.array([-np.cos(yaw), -np.sin(yaw), 0.0])
        np.testing.assert_allclose(in_palm[row], expected, atol=1e-9)
    assert np.allclose(np.linalg.norm(normals, axis=-1), 1.0)
    assert np.all(np.linalg.norm(positions[0] - palm[:3, 3], axis=-1) < 0.25)


def test_subset_and_unknown_link(model) -> None:
    pads = build_hand_pads(model)
    sub = pads.subset(["thumb_link_1", "index_link_2"])
    assert sub.links == ("thumb_link_1", "index_link_2")
    assert np.allclose(sub.offsets[1], pads.offsets[pads.index("index_link_2")])
    with pytest.raises(InvalidInputError, match="not a torque-sensed"):
        pads.index("hand_palm")


def test_observation_model_matches_the_paper() -> None:
    model = ObservationModel(eta=0.9, lam=50.0, d_max=0.05, floor=1e-3, normal_test=True)
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    d = np.array([0.0, 0.01, 0.049, 0.051, -0.002])
    h = model.expected_contact(d, up, down)
    assert np.allclose(h[:3], 0.9 * np.exp(-50.0 * np.maximum(d[:3], 0.0)))
    assert h[3] == 0.0 and h[4] == pytest.approx(0.9)
    # Same distance, but the pad faces away from the surface: no contact expected.
    assert model.expected_contact(0.0, up, up) == 0.0
    p = model.contact_probability(d, up, down)
    assert p.min() >= 1e-3 and p.max() <= 1 - 1e-3
    log_contact = model.log_likelihood(True, d, up, down)
    log_free = model.log_likelihood(False, d, up, down)
    assert np.allclose(np.exp(log_contact) + np.exp(log_free), 1.0)
    assert np.all(np.isfinite(log_contact)) and np.all(np.isfinite(log_free))


def test_observation_model_rejects_nonsense() -> None:
    with pytest.raises(InvalidInputError):
        ObservationModel(eta=1.5)
    with pytest.raises(InvalidInputError):
        ObservationModel(d_max=-0.1)


def test_normal_test_is_off_by_default_and_zero_pads_pass_it() -> None:
    up = np.array([0.0, 0.0, 1.0])
    strict = ObservationModel(normal_test=True)
    lenient = ObservationModel()
    assert strict.expected_contact(0.0, up, up) == 0.0
    assert strict.expected_contact(0.0, up, np.zeros(3)) == pytest.approx(strict.eta)  # an arm link: any side
    assert lenient.expected_contact(0.0, up, up) == pytest.approx(lenient.eta)
    assert lenient.expected_contact(0.05) == 0.0  # beyond d_max either way
    with pytest.raises(InvalidInputError, match="normal test"):
        strict.expected_contact(0.0)


def test_probes_cover_phalanges_palm_and_wrist_from_the_robot_model(model) -> None:
    from regrasp_common.core.link_spheres import build_link_spheres
    from regrasp_common.core.observation import SENSED_ARM_LINKS, build_link_probes

    probes = build_link_probes(model, ObservationModel())
    assert probes.links == model.hand_links + SENSED_ARM_LINKS
    palm = probes.index("hand_palm")
    cover = build_link_spheres(model, max_error=0.015, links=("hand_palm",))
    assert np.allclose(probes.centers[probes.owner == palm], cover.centers)
    thumb = probes.index("thumb_link_1")
    z = probes.centers[probes.owner == thumb][:, 2]
    r = model.hand.phalanx_radius
    assert z.min() == pytest.approx(r) and z.max() == pytest.approx(model.phalanx_length("thumb_link_1") - r)
    assert probes.chains[thumb] == ("thumb", 1) and probes.chains[palm] is None
    sub = probes.subset(("hand_palm", "index_link_2"))
    assert sub.links == ("hand_palm", "index_link_2") and np.all(np.diff(sub.owner) >= 0)
    with pytest.raises(InvalidInputError, match="not sensed"):
        build_link_probes(model, ObservationModel(links=("lbr_iiwa_link_2",)))
