"""One observation model: the planner's expected contacts are the belief's likelihood (no ROS).

Both packages call ``regrasp_common.core.observation.evaluate_links`` with one
``ObservationModel``; here the planner's h(x, p) for configurations near the pre-grasp is
turned into p(contact) and compared, link by link, with the belief's log-likelihood of a
one-link reading at the same configuration and object pose: the same numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

from regrasp_belief.core.likelihood import HandGeometry, contact_log_likelihood
from regrasp_common.core.grasping import pregrasp_wrist_pose
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import ObjectModel, load_object
from regrasp_common.core.observation import ObservationModel, object_bounds
from regrasp_common.core.se3 import Pose
from regrasp_planner.core.belief import PlanningBelief
from regrasp_planner.core.config import PlannerConfig
from regrasp_planner.core.costs import CostModel


@pytest.fixture(scope="module")
def mug() -> ObjectModel:
    return load_object("mug")


@pytest.mark.parametrize("model", [ObservationModel(), ObservationModel(eta=0.8, lam=120.0, d_max=0.03,
                                                                        normal_test=True, normal_tolerance=0.2)])
def test_planner_prediction_equals_belief_likelihood_per_link(kinematics: Kinematics, mug: ObjectModel,
                                                              model: ObservationModel) -> None:
    assert mug.grasp is not None
    rng = np.random.default_rng(5)
    pose = Pose(np.array([0.6, 0.02, 0.0]), np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)]))
    # The closed fingers at the pre-grasp wrist: links touch or enter the mug (the caging
    # pre-shape itself clears it by 2-4 cm, where every h is below 0.05).
    hand = kinematics.model.hand_vector(mug.grasp.closed_fingers)
    base = kinematics.solve_ik(pregrasp_wrist_pose(pose, mug.grasp), rng=rng, hand_q=hand).require()
    costs = CostModel(kinematics, mug, PlannerConfig(), observation=model)
    geometry = HandGeometry.build(kinematics.model, kinematics, observation=model)
    assert costs.probes.links == geometry.links
    assert {"hand_palm", "lbr_iiwa_link_7", "lbr_iiwa_link_6"} <= set(geometry.links)
    assert model.digest(costs.probes) == model.digest(geometry.probes)
    box = object_bounds(mug.mesh.vertices)
    compared = 0
    for q in base + rng.normal(0.0, 0.03, size=(6, base.size)) * (np.arange(base.size) < 7):
        h = costs.expected_contacts(q[None], PlanningBelief.point(pose))[0, 0]  # (L,)
        predicted = model.probability(h)
        for j, link in enumerate(geometry.links):
            chain = geometry.probes.chains[j]
            # A contact on a finger's proximal phalanx is evidence about the distal ones too
            # (reading_groups): compare those links as no-contact readings, the others as contacts.
            distal = chain is None or not any(c is not None and c[0] == chain[0] and c[1] > chain[1]
                                              for c in geometry.probes.chains)
            ll, _, _ = contact_log_likelihood(geometry, mug.field, model, q, (link,), np.array([distal]),
                                              pose.position[None], pose.rotation.as_matrix()[None],
                                              object_box=box)
            expected = np.log(predicted[j]) if distal else np.log1p(-predicted[j])
            assert ll[0] == pytest.approx(expected, rel=0.0, abs=1e-12), link
            compared += 1
        assert np.any(h > 0.05)  # some links do expect a contact here
    assert compared == 6 * len(geometry.links)


def test_digest_changes_with_any_parameter(kinematics: Kinematics) -> None:
    base = ObservationModel()
    variants = [ObservationModel(lam=150.0), ObservationModel(normal_test=True), ObservationModel(floor=0.01),
                ObservationModel(links=("index_link_2", "hand_palm")), ObservationModel(probes_per_link=4)]
    digests = {model.digest() for model in variants} | {base.digest()}
    assert len(digests) == len(variants) + 1
    assert base.digest() == ObservationModel().digest()


def test_belief_and_planner_nodes_check_one_model_at_start_up() -> None:
    """Both nodes publish the digest of the model they declared; the planner refuses a different one."""
    from rclpy.action import ActionClient
    from rclpy.parameter import Parameter

    from regrasp_belief.node import BeliefNode
    from regrasp_common import conversions as cv
    from regrasp_common import names
    from regrasp_common.testing import InProcessGraph
    from regrasp_interfaces.action import PlanGrasp
    from regrasp_planner.node import PlannerNode

    def graph(belief_lambda: float) -> InProcessGraph:
        return InProcessGraph(lambda context: [
            BeliefNode(context=context, parameter_overrides=[Parameter("obs_lambda", value=belief_lambda)]),
            PlannerNode(context=context, parameter_overrides=[Parameter("arm_nodes", value=50),
                                                              Parameter("obs_lambda", value=200.0)])],
            client_name="observation_test_client")

    same = graph(200.0)
    try:
        belief, planner = same.nodes
        same.wait_for(lambda: planner._belief_digest is not None, what="the belief's digest at the planner")
        assert planner._belief_digest == belief.observation_digest == planner.observation_digest
    finally:
        same.close()
    other = graph(150.0)
    try:
        belief, planner = other.nodes
        other.wait_for(lambda: planner._belief_digest is not None, what="the belief's digest at the planner")
        assert belief.observation_digest != planner.observation_digest
        plans = ActionClient(other.client, PlanGrasp, names.PLAN_GRASP)
        assert plans.wait_for_server(timeout_sec=10.0)
        start = cv.joint_state_to_ros(planner.robot.joint_names, planner.robot.home)
        handle = other.result(plans.send_goal_async(PlanGrasp.Goal(strategy="regrasp_ig", start=start,
                                                                   time_budget=1.0)))
        result = other.result(handle.get_result_async()).result
        assert not result.success and "observation model" in result.message
    finally:
        other.close()
