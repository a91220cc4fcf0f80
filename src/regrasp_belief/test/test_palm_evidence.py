"""A palm contact (sensed from the arm's torques) moves the belief (no ROS; uses regrasp_sim's core)."""

from __future__ import annotations

import numpy as np
import trimesh

from regrasp_belief.core.belief import BeliefConfig, ParticleBelief, pose_error
from regrasp_belief.core.likelihood import HandGeometry
from regrasp_common.core.contacts import TactileObservation
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import load_object
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import time_parameterize
from regrasp_sim.core.execution import Outcome, execute_trajectory
from regrasp_sim.core.world import HandSim


def test_palm_contact_on_a_post_pulls_the_belief_under_the_palm(robot, kinematics: Kinematics, tmp_path) -> None:
    height = 0.15
    mesh = trimesh.creation.box(extents=(0.02, 0.02, height))
    mesh.apply_translation((0.0, 0.0, height / 2))
    mesh.export(tmp_path / "post.obj")
    post = load_object(str(tmp_path / "post.obj"))
    truth = Pose(np.array([0.6, 0.0, 0.0]))
    # The belief is 5 cm off along the palm's x: only poses under the palm (and clear of the
    # fingers and the thumb) explain a palm contact. The palm face is 12 cm across, so the
    # reading confines the post to about +-7 cm of the palm centre: the posterior keeps the
    # part of the prior inside that band (measured 3.5 of 5.1 cm with this seed).
    believed = Pose(np.array([0.65, 0.0, 0.0]))
    sim = HandSim(robot, post)
    try:
        sim.place_object(truth, free=False)
        sim.reset_robot(robot.home)
        hand = np.full(14, robot.hand.joint_lower + 0.05)  # wide open: the fingers pass beside the post
        rng = np.random.default_rng(0)
        waypoints = [sim.joint_positions]
        for above in np.linspace(0.08, -0.02, 6):  # palm face from 8 cm above the post top to 2 cm below
            target = Pose(np.array([0.6, 0.0, height + robot.hand.palm_size[2] + above]), np.array([0.0, 1.0, 0.0, 0.0]))
            waypoints.append(kinematics.solve_ik(target, rng=rng, hand_q=hand, seeds=waypoints[-1][None, :7]).require())
        trajectory = time_parameterize(np.array(waypoints), joint_names=robot.joint_names,
                                       velocity_limits=robot.velocity_limits, speed_scale=0.3)
        result = execute_trajectory(sim, trajectory)
    finally:
        sim.close()
    assert result.outcome == Outcome.CONTACT and [c.link for c in result.contacts] == ["hand_palm"], result.message
    geometry = HandGeometry.build(robot, kinematics)
    belief = ParticleBelief(post, geometry, config=BeliefConfig(num_particles=500, calibration_position_std=0.03),
                            rng=np.random.default_rng(4))
    belief.initialize([believed])
    prior, _ = pose_error(belief.estimate().mean, truth, post)
    observation = TactileObservation(result.contacts, result.observed_links)
    outcome = belief.update(observation, result.stop_q, result.path.positions)
    assert outcome.updated and "1 contact(s)" in outcome.reason, outcome.reason
    posterior, _ = pose_error(belief.estimate().mean, truth, post)
    assert posterior < 0.75 * prior, (prior, posterior)
    # Without the palm reading (what the belief got before: no contact anywhere) it cannot tell.
    blind = ParticleBelief(post, geometry, config=BeliefConfig(num_particles=500, calibration_position_std=0.03),
                           rng=np.random.default_rng(4))
    blind.initialize([believed])
    hand_only = tuple(link for link in result.observed_links if link in robot.hand_links)
    blind.update(TactileObservation((), hand_only), result.stop_q, result.path.positions)
    blind_error, _ = pose_error(blind.estimate().mean, truth, post)
    assert posterior < blind_error
