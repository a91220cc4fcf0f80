"""Palm and wrist contacts from the arm's joint-torque residuals (no ROS)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh

from regrasp_common.core.contacts import SOURCE_ENVIRONMENT, SOURCE_OBJECT, TactileObservation
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import load_object
from regrasp_common.core.observation import SENSED_ARM_LINKS
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import Trajectory, time_parameterize
from regrasp_sim.core.contact_sensing import fit_point_contact, point_jacobians
from regrasp_sim.core.execution import Outcome, execute_trajectory
from regrasp_sim.core.world import HandSim

POST_HEIGHT = 0.15
"""A 2 cm square post: thin enough for the open fingers to pass beside it, so the palm lands on top."""


def post_mesh(directory: Path) -> Path:
    mesh = trimesh.creation.box(extents=(0.02, 0.02, POST_HEIGHT))
    mesh.apply_translation((0.0, 0.0, POST_HEIGHT / 2))
    path = directory / "post.obj"
    mesh.export(path)
    return path


def palm_descent(kin: Kinematics, start: np.ndarray, xy: tuple[float, float], *, top: float,
                 depth: float = 0.02) -> Trajectory:
    """The open hand (palm facing down) lowered until its front face is ``depth`` below ``top``."""
    model = kin.model
    hand = np.full(len(model.hand_joint_names), model.hand.joint_lower + 0.05)
    rng = np.random.default_rng(0)
    waypoints = [start]
    for above in np.linspace(0.08, -depth, 6):
        target = Pose(np.array([xy[0], xy[1], top + model.hand.palm_size[2] + above]), np.array([0.0, 1.0, 0.0, 0.0]))
        waypoints.append(kin.solve_ik(target, rng=rng, hand_q=hand, seeds=waypoints[-1][None, :7]).require())
    return time_parameterize(np.array(waypoints), joint_names=model.joint_names,
                             velocity_limits=model.velocity_limits, speed_scale=0.3)


@pytest.fixture(scope="module")
def post_world(robot: RobotModel, tmp_path_factory: pytest.TempPathFactory) -> Iterator[HandSim]:
    sim = HandSim(robot, load_object(str(post_mesh(tmp_path_factory.mktemp("post")))))
    yield sim
    sim.close()


def test_fit_recovers_a_known_point_force(kinematics: Kinematics, robot: RobotModel) -> None:
    q = robot.home.copy()
    links = ("hand_palm", "lbr_iiwa_link_6")
    frames = kinematics.link_poses(q, links)[0]
    jac = np.array([kinematics.jacobian(q, link) for link in links])
    local = np.array([[0.0, 0.0, 0.08], [0.0, 0.03, 0.08], [0.05, 0.0, 0.0]])  # two palm points, one on link 6
    owner = np.array([0, 0, 1])
    points = np.einsum("qij,qj->qi", frames[owner, :3, :3], local) + frames[owner, :3, 3]
    normals = np.einsum("qij,qj->qi", frames[owner, :3, :3], np.array([[0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0]]))
    jp = point_jacobians(jac[owner], frames[owner, :3, 3], points)
    force = -20.0 * normals[1] + np.array([1.0, -2.0, 0.5])  # pushes into the palm's side
    fit = fit_point_contact(-(jp[1].T @ force), jp, normals)
    assert fit.index == 1 and fit.error < 1e-6 and fit.explained > 0.999
    assert np.allclose(fit.force, force, atol=1e-6)
    # The front face pushed straight in: the line of action passes other points, the face's fits.
    front = fit_point_contact(-(jp[0].T @ (-30.0 * normals[0])), jp, normals)
    assert front.index == 0 and np.allclose(front.force, -30.0 * normals[0], atol=1e-6)


def test_palm_landing_on_the_object_is_a_palm_contact(post_world: HandSim, kinematics: Kinematics) -> None:
    sim = post_world
    sim.place_object(Pose(np.array([0.6, 0.0, 0.0])), free=False)
    sim.reset_robot(sim.robot.home)
    result = execute_trajectory(sim, palm_descent(kinematics, sim.joint_positions, (0.6, 0.0), top=POST_HEIGHT))
    assert result.outcome == Outcome.CONTACT, result.message
    assert [c.link for c in result.contacts] == ["hand_palm"]
    contact = result.contacts[0]
    assert contact.source == SOURCE_OBJECT and contact.force_estimate > 1.0
    truth = [c for c in sim.truth_contacts() if c.robot_link == "hand_palm" and c.other == "object"]
    assert truth and min(np.linalg.norm(c.position - contact.position) for c in truth) < 0.03
    assert contact.normal @ np.array([0.0, 0.0, -1.0]) > 0.9  # the palm's front face, facing down
    assert set(SENSED_ARM_LINKS) <= set(result.observed_links)
    assert set(sim.robot.hand_links) <= set(result.observed_links)


def test_wrist_hitting_the_table_is_an_environment_contact(world: HandSim, kinematics: Kinematics) -> None:
    world.place_object(Pose(np.array([0.6, 0.5, 0.0])), free=False)  # out of the way
    world.reset_robot(world.robot.home)
    rng = np.random.default_rng(0)
    # Palm facing up, lowered towards the table: the wrist (link 6) meets the table top first.
    waypoints = [world.joint_positions]
    for height in np.linspace(0.3, 0.1, 5):
        target = Pose(np.array([0.6, 0.0, height]), np.array([0.0, 0.0, 0.0, 1.0]))
        waypoints.append(kinematics.solve_ik(target, rng=rng, hand_q=np.zeros(14),
                                             seeds=waypoints[-1][None, :7]).require())
    waypoints.append(waypoints[-1] + (waypoints[-1] - waypoints[-2]) * 3.0)
    trajectory = time_parameterize(np.array(waypoints), joint_names=world.robot.joint_names,
                                   velocity_limits=world.robot.velocity_limits, speed_scale=0.5)
    result = execute_trajectory(world, trajectory)
    assert result.outcome == Outcome.CONTACT, result.message
    assert result.contacts and {c.link for c in result.contacts} <= set(SENSED_ARM_LINKS)
    assert all(c.source == SOURCE_ENVIRONMENT for c in result.contacts)
    assert TactileObservation(result.contacts, result.observed_links).touched_environment
    assert any(c.other == "table" for c in world.truth_contacts())
