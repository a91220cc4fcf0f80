"""The grasp spec's quality at the true pose: the reference epsilon of a trial."""

from __future__ import annotations

import numpy as np

from regrasp_common.core.grasp_quality import GraspQuality
from regrasp_common.core.grasping import solve_pregrasp
from regrasp_common.core.kinematics import Kinematics
from regrasp_sim.core.execution import close_hand
from regrasp_sim.core.world import HandSim


def nominal_grasp_quality(sim: HandSim, kinematics: Kinematics, *, mu: float, seed: int = 0) -> GraspQuality:
    """Teleport to the pre-grasp at the true object pose, close, measure; the world is restored."""
    grasp = sim.object_model.grasp
    if grasp is None:
        return GraspQuality(force_closure=False, epsilon=float("nan"), num_contacts=0, metric="L1")
    ik = solve_pregrasp(kinematics, sim.true_object_pose(), grasp, rng=np.random.default_rng(seed),
                        seeds=sim.robot.home[None, :7])
    if not ik.success:
        return GraspQuality(force_closure=False, epsilon=float("nan"), num_contacts=0, metric="L1")
    closed = sim.robot.hand_vector(grasp.closed_fingers)
    with sim.saved():
        sim.reset_robot(ik.q)
        return close_hand(sim, closed, mu=mu).quality
