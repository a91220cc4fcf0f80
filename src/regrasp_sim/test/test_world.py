"""The simulated world without ROS: robot, camera, torque-sensed contacts, execution, grasps."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from regrasp_common.core.contacts import SOURCE_ENVIRONMENT, SOURCE_OBJECT
from regrasp_common.core.grasping import backed_off, pregrasp_wrist_pose, solve_pregrasp, straight_approach
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import load_object
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import Trajectory, time_parameterize
from regrasp_sim.core.execution import ExecutionOptions, Outcome, close_hand, execute_trajectory
from regrasp_sim.core.nominal import nominal_grasp_quality
from regrasp_sim.core.world import HandSim


def _place(sim: HandSim, x: float = 0.6, y: float = 0.05, yaw: float = 0.2) -> Pose:
    sim.reset_robot(sim.robot.home)
    return sim.place_object(Pose(np.array([x, y, sim.object_model.rest_z]),
                                 Rotation.from_euler("z", yaw).as_quat()), free=False)


def _approach(sim: HandSim, kin: Kinematics, believed: Pose, rng: np.random.Generator) -> Trajectory:
    assert sim.object_model.grasp is not None
    waypoints = straight_approach(kin, sim.joint_positions, believed, sim.object_model.grasp, rng=rng)
    return time_parameterize(waypoints, joint_names=sim.robot.joint_names,
                             velocity_limits=sim.robot.velocity_limits, speed_scale=0.4)


def test_robot_loads_with_21_named_joints(world: HandSim) -> None:
    assert len(world.robot.joint_names) == 21
    movable = [p.getJointInfo(world.robot_id, i, physicsClientId=world.client_id)
               for i in range(p.getNumJoints(world.robot_id, physicsClientId=world.client_id))]
    names = [info[1].decode() for info in movable if info[2] != p.JOINT_FIXED]
    assert names == list(world.robot.joint_names)


def test_depth_cloud_sees_the_object_where_it_is(world: HandSim) -> None:
    truth = _place(world, 0.62, -0.04)
    depth = world.render_depth()
    assert np.isfinite(depth).mean() > 0.5
    points = world.config.camera.optical_pose().transform_points(world.depth_points(depth))
    # Above the table, within 25 cm of the mug and below the hand at home (30 cm up).
    near = np.linalg.norm(points[:, :2] - truth.position[:2], axis=1) < 0.25
    above_table = points[near & (points[:, 2] > 0.01) & (points[:, 2] < 0.2)]
    assert len(above_table) > 200
    # Everything seen there is on the mug: within its extent of the axis, not above it.
    assert np.linalg.norm(above_table[:, :2] - truth.position[:2], axis=1).max() < 0.085
    assert above_table[:, 2].max() < 0.1 + 0.005
    table = points[np.abs(points[:, 2]) < 0.005]
    assert len(table) > 0.3 * len(points)


def test_free_motion_stays_below_the_contact_threshold(world: HandSim, kinematics: Kinematics,
                                                       rng: np.random.Generator) -> None:
    _place(world, 0.6, 0.4)  # object well out of the way
    q_goal = world.robot.home.copy()
    q_goal[:7] += np.array([0.4, -0.2, 0.3, 0.3, -0.3, 0.2, 0.5])
    q_goal[7:] = 0.8  # the fingers close in free space
    trajectory = time_parameterize(np.array([world.robot.home, q_goal]), joint_names=world.robot.joint_names,
                                   velocity_limits=world.robot.velocity_limits, speed_scale=0.5)
    peak = np.zeros(14)

    def record(sim: HandSim) -> None:
        np.maximum(peak, sim.residual[7:], out=peak)

    world.on_step = record
    try:
        result = execute_trajectory(world, trajectory, options=ExecutionOptions(guarded=True))
    finally:
        world.on_step = None
    assert result.outcome == Outcome.COMPLETED, result.message
    assert result.contacts == ()
    assert peak.max() < 0.5 * world.config.hand_torque_threshold
    assert np.allclose(result.stop_q, q_goal, atol=0.02)


@pytest.mark.parametrize("object_name", ["mug", "box", "cylinder"])
def test_grasp_at_true_pose_has_force_closure_and_sensed_links_match_truth(
        robot, kinematics: Kinematics, object_name: str, rng: np.random.Generator) -> None:
    sim = HandSim(robot, load_object(object_name))
    try:
        truth = _place(sim)
        trajectory = _approach(sim, kinematics, truth, rng)
        approach = execute_trajectory(sim, trajectory)
        assert approach.outcome == Outcome.COMPLETED, approach.message
        assert sim.object_model.grasp is not None
        closed = close_hand(sim, robot.hand_vector(sim.object_model.grasp.closed_fingers))
        assert closed.quality.force_closure
        assert closed.quality.epsilon > 0.02
        sensed = {c.link for c in closed.contacts}
        touching = {c.robot_link for c in sim.truth_contacts() if c.other == "object"}
        assert sensed == touching
        assert all(c.source == SOURCE_OBJECT for c in closed.contacts)
        nominal = nominal_grasp_quality(sim, kinematics, mu=0.5)
        assert nominal.force_closure and nominal.epsilon > 0.02
    finally:
        sim.close()


def test_guarded_approach_stops_on_the_links_that_hit_the_displaced_object(
        world: HandSim, kinematics: Kinematics, rng: np.random.Generator) -> None:
    truth = _place(world, 0.6, 0.05, yaw=0.2)
    # The robot believes the mug is 5 cm off along the object's x axis: the thumb side
    # (object +x) comes down onto the rim. (The caging pre-shape clears 3 cm offsets, see
    # ``regrasp bench grasp``; at 5 cm the thumb's root is 1 cm from the cup's axis.)
    believed = Pose(truth.position - truth.rotation.apply([0.05, 0.0, 0.0]), truth.quaternion)
    result = execute_trajectory(world, _approach(world, kinematics, believed, rng))
    assert result.outcome == Outcome.CONTACT, result.message
    sensed = {c.link for c in result.contacts}
    assert sensed and all(link.startswith("thumb") for link in sensed)
    touching = {c.robot_link for c in world.truth_contacts() if c.other == "object"}
    assert sensed <= touching
    assert all(c.source == SOURCE_OBJECT for c in result.contacts)
    assert result.fraction_executed < 1.0
    # The robot holds where it stopped, and the executed path ends there.
    world.step(60)
    assert np.allclose(world.joint_positions[:7], result.stop_q[:7], atol=0.01)
    assert np.allclose(result.path.positions[-1], result.stop_q)
    # The pad estimate is on the link that felt it, near the true contact.
    for contact in result.contacts:
        nearest = min(np.linalg.norm(c.position - contact.position) for c in world.truth_contacts()
                      if c.robot_link == contact.link)
        assert nearest < 0.06


def test_table_contact_is_flagged_as_environment(world: HandSim, kinematics: Kinematics,
                                                 rng: np.random.Generator) -> None:
    _place(world, 0.6, 0.45)  # no object under the hand
    assert world.object_model.grasp is not None
    # Believe a mug sunk 9 cm into the table at (0.6, -0.1): the fingers reach the table top.
    believed = Pose(np.array([0.6, -0.1, -0.09]), np.array([0.0, 0.0, 0.0, 1.0]))
    result = execute_trajectory(world, _approach(world, kinematics, believed, rng))
    assert result.outcome == Outcome.CONTACT, result.message
    assert result.contacts and all(c.source == SOURCE_ENVIRONMENT for c in result.contacts)


def test_saved_restores_the_world(world: HandSim) -> None:
    _place(world)
    before = world.joint_positions
    with world.saved():
        world.reset_robot(world.robot.home + 0.1)
        world.step(10)
    assert np.allclose(world.joint_positions, before, atol=1e-9)


def test_pregrasp_wrist_is_above_the_object(world: HandSim) -> None:
    truth = _place(world)
    assert world.object_model.grasp is not None
    wrist = pregrasp_wrist_pose(truth, world.object_model.grasp)
    start = backed_off(wrist, world.object_model.grasp.approach_offset)
    assert wrist.position[2] > truth.position[2] + 0.1
    assert start.position[2] == pytest.approx(wrist.position[2] + world.object_model.grasp.approach_offset)
    ik = solve_pregrasp(Kinematics(world.robot), truth, world.object_model.grasp,
                        rng=np.random.default_rng(0))
    assert ik.success


def test_a_rebuilt_world_repeats_a_fresh_one_bit_for_bit(robot) -> None:
    """Lockstep determinism: set-up (rebuild + place + settle step, then the nominal epsilon, as
    the node runs them) and the same guarded approach give identical results in a fresh world
    and after another trial."""
    kin = Kinematics(robot)
    pose = Pose(np.array([0.61, 0.03, 0.0]), Rotation.from_euler("z", 0.8).as_quat())

    def setup(sim: HandSim) -> float:
        sim.rebuild(with_object=False)
        sim.reset_robot(robot.home)
        sim.place_object(Pose(pose.position + [0, 0, sim.object_model.rest_z], pose.quaternion))
        sim.step()
        return nominal_grasp_quality(sim, kin, mu=0.5).epsilon

    def attempt(sim: HandSim) -> tuple[float, object]:
        epsilon = setup(sim)
        truth = sim.true_object_pose()
        # 5 cm off: the approach stops on a contact (the caging hand clears 3 cm), so the
        # contact readings are compared too.
        believed = Pose(truth.position - truth.rotation.apply([0.05, 0.0, 0.0]), truth.quaternion)
        result = execute_trajectory(sim, _approach(sim, kin, believed, np.random.default_rng(0)))
        return epsilon, result

    fresh, used = HandSim(robot, load_object("mug")), HandSim(robot, load_object("mug"))
    try:
        # Another trial first in ``used``: elsewhere, a contact, a closing on the object.
        _place(used, 0.58, -0.06, 1.9)
        used.step(50)
        execute_trajectory(used, _approach(used, kin, used.true_object_pose(), np.random.default_rng(1)))
        close_hand(used, robot.hand_vector(used.object_model.grasp.closed_fingers))
        (eps_a, a), (eps_b, b) = attempt(fresh), attempt(used)
    finally:
        fresh.close()
        used.close()
    assert a.outcome == Outcome.CONTACT, a.message
    assert a.outcome == Outcome.CONTACT and a.contacts
    assert eps_a == eps_b and a.outcome == b.outcome and a.message == b.message
    assert np.array_equal(a.stop_q, b.stop_q) and np.array_equal(a.path.positions, b.path.positions)
    assert [(c.link, c.torque_residual, tuple(c.position)) for c in a.contacts] == \
        [(c.link, c.torque_residual, tuple(c.position)) for c in b.contacts]
