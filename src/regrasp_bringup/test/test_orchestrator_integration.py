"""orchestrator_node in-process, alone: every call has a timeout, bad goals are refused, it keeps serving."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.parameter import Parameter

from regrasp_bringup.orchestrator_node import OrchestratorNode
from regrasp_common import names, qos
from regrasp_common.testing import InProcessGraph, graph_report, node_leaves_the_graph, start_up_refusal
from regrasp_interfaces.action import RunTrial


class Harness(InProcessGraph):
    def __init__(self) -> None:
        super().__init__(lambda context: [OrchestratorNode(context=context, parameter_overrides=[
            Parameter("timeout_connect", value=0.5)])], client_name="test_orchestrator_client")
        self.node = self.nodes[0]
        self.status = self.watch(names.status_topic(names.ORCHESTRATOR_NODE), DiagnosticArray, qos.LATCHED)
        self.action = ActionClient(self.client, RunTrial, names.RUN_TRIAL)

    def run(self, goal: RunTrial.Goal, timeout: float = 30.0) -> tuple[bool, RunTrial.Result | None]:
        assert self.action.wait_for_server(timeout_sec=10.0), \
            f"no {names.RUN_TRIAL} server: {graph_report(self.client, names.RUN_TRIAL)}"
        handle = self.result(self.action.send_goal_async(goal), timeout)
        if not handle.accepted:
            return False, None
        return True, self.result(handle.get_result_async(), timeout).result



def _refuse_constant(name: str) -> None:
    raise AssertionError(f"record_json holds {name}: not strict JSON")


@pytest.fixture()
def harness() -> Iterator[Harness]:
    h = Harness()
    yield h
    h.close()


def test_missing_nodes_time_out_with_a_reason_and_the_node_keeps_serving(harness: Harness) -> None:
    for _ in range(2):  # the second trial proves the first one left nothing behind
        accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=2))
        assert accepted and result is not None
        assert not result.success
        assert result.failure_reason.startswith("timeout: perception/set_parameters service")
        # Strict JSON (what jq and browsers accept): the trial's NaN fields travel as null.
        record = json.loads(result.record_json, parse_constant=_refuse_constant)
        assert record["strategy"] == "regrasp" and record["seed"] == 3 and record["iterations"] == 0
        assert record["epsilon"] is None and record["initial_linear_error_m"] is None
        assert record["params"]["induced_error_m"] > 0.0
    assert any(s.status and "DONE" in s.status[0].message for s in harness.status)


@pytest.mark.parametrize("goal, reason", [
    (RunTrial.Goal(seed=1, strategy="greedy", max_iterations=1), "unknown strategy 'greedy'"),
    (RunTrial.Goal(seed=1, strategy="regrasp", regime="foggy"), "unknown trial regime 'foggy'"),
    (RunTrial.Goal(seed=-5, strategy="regrasp"), "seed must be >= 0, got -5"),
    (RunTrial.Goal(seed=1, strategy="regrasp", max_iterations=1000000), "max_iterations must be in [1, 100]"),
])
def test_a_nonsensical_goal_is_rejected_with_a_clear_reason_and_the_node_keeps_serving(
        harness: Harness, goal: RunTrial.Goal, reason: str) -> None:
    accepted, result = harness.run(goal)
    assert not accepted and result is None  # rejected in the goal callback, never accepted then aborted
    deadline = time.monotonic() + 5.0
    while not any(s.status and s.status[0].level == DiagnosticStatus.ERROR and reason in s.status[0].message
                  and "\n" not in s.status[0].message for s in harness.status):
        assert time.monotonic() < deadline, "no error on the status topic"
        time.sleep(0.02)
    accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=1))
    assert accepted and result is not None and result.failure_reason.startswith("timeout: ")


def test_an_idle_orchestrator_runs_no_timer(harness: Harness) -> None:
    """Event-driven: no polling timer while idle, and none left behind by a trial."""
    assert list(harness.node.timers) == []
    accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", regime="miscalibrated"))
    assert accepted and result is not None and result.failure_reason.startswith("timeout: ")
    assert json.loads(result.record_json)["regime"] == "miscalibrated"
    assert list(harness.node.timers) == []


def test_only_a_newer_ground_truth_belongs_to_this_setup() -> None:
    """Paired trials re-place the object where the previous run had it: the old truth message
    (and the old cloud its stamp would admit) must not be taken for the new set-up's."""
    import numpy as np
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Header

    from regrasp_bringup.orchestrator_node import truth_of_this_setup
    from regrasp_common import conversions as cv
    from regrasp_common.core.se3 import Pose

    truth = Pose(np.array([0.6, 0.02, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))

    def message(sec: int, pose: Pose) -> PoseStamped:
        msg = cv.pose_stamped_to_ros(pose, Header(frame_id=names.WORLD_FRAME))
        msg.header.stamp = Time(sec=sec)
        return msg

    previous_run = message(100, truth)
    elsewhere = Pose(np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    assert not truth_of_this_setup(previous_run, previous_run, truth)  # same pose, not newer
    assert truth_of_this_setup(message(101, truth), previous_run, truth)
    assert not truth_of_this_setup(message(102, elsewhere), previous_run, truth)
    assert truth_of_this_setup(previous_run, None, truth)
    assert not truth_of_this_setup(None, None, truth)


def test_the_record_carries_graded_contact_and_the_object_set_between_goals(harness: Harness) -> None:
    """``regrasp experiment --objects`` sets the orchestrator's object before each goal."""
    harness.node.set_parameters([Parameter("object", value="box")])
    accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=2))
    assert accepted and result is not None
    record = json.loads(result.record_json)
    assert record["object"] == "box" and record["graded_contact"] is True


def test_a_plan_result_gives_the_machine_the_approach_its_duration_and_entry_time() -> None:
    import numpy as np

    from regrasp_bringup.orchestrator_node import _plan_reply
    from regrasp_common import conversions as cv
    from regrasp_common.core.robot_model import build_robot_model
    from regrasp_common.core.trajectory import Trajectory
    from regrasp_interfaces.action import PlanGrasp

    robot = build_robot_model()
    names_reversed = tuple(reversed(robot.joint_names))  # the reply is reordered to the robot's order
    positions = np.stack([robot.home, robot.home + 0.01, robot.home + 0.02])
    approach = Trajectory(names_reversed, np.array([0.0, 1.0, 2.5]), positions[:, ::-1])
    result = PlanGrasp.Result(success=True, approach=cv.trajectory_to_ros(approach),
                              grasp=cv.trajectory_to_ros(approach), entry_time=1.5)
    reply = _plan_reply(result)
    assert reply.entry_time_s == 1.5 and reply.approach_duration_s == 2.5
    assert reply.approach_q is not None and np.allclose(reply.approach_q, positions)
    assert np.allclose(reply.approach_end_q, positions[-1])
    assert reply.approach_times is not None and np.allclose(reply.approach_times, [0.0, 1.0, 2.5])  # a resume's
    assert _plan_reply(PlanGrasp.Result(success=False)).approach_q is None
    assert _plan_reply(PlanGrasp.Result(success=False)).approach_times is None


def test_a_node_tested_alone_is_on_a_domain_of_its_own_and_a_failed_wait_says_what_it_saw(
        harness: Harness, ros_domain: int) -> None:
    """No other test's graph (nor a killed node's leftovers) shares the harness's domain; and the
    message of a wait that failed lists what the client saw of the graph."""
    assert harness.domain_id != ros_domain
    assert harness.action.wait_for_server(timeout_sec=10.0)
    report = graph_report(harness.client, names.RUN_TRIAL)
    assert f"/{names.ORCHESTRATOR_NODE}" in report and "test_orchestrator_client" in report
    assert f"{names.RUN_TRIAL}/_action/send_goal (1 servers, 1 clients)" in report
    assert f"{names.RUN_TRIAL}/_action/status (1 pub, 1 sub)" in report


def test_a_destroyed_orchestrator_leaves_the_graph_with_its_action_server_and_clients() -> None:
    from rclpy.action import ActionServer
    from rclpy.node import Node

    def bare_server(context):  # type: ignore[no-untyped-def]
        node = Node("bare_action_server", context=context)
        ActionServer(node, RunTrial, "/bare/run_trial", execute_callback=lambda _handle: RunTrial.Result())
        return node

    assert not node_leaves_the_graph(bare_server)  # the probe sees what rclpy leaves behind
    assert node_leaves_the_graph(lambda context: OrchestratorNode(context=context))


# -- the contact policy's parameters (on_contact, max_replans_per_attempt, contact_backoff) --
@pytest.mark.parametrize(("name", "value", "why"), [
    ("on_contact", "sometimes", "on_contact must be one of withdraw, replan_from_contact, got 'sometimes'"),
    ("max_replans_per_attempt", -1, "max_replans_per_attempt must be an integer >= 0, got -1"),
    ("contact_backoff", 0.0, "contact_backoff must be a finite distance > 0 [m], got 0.0"),
    ("contact_backoff", -0.02, "contact_backoff must be a finite distance > 0 [m], got -0.02"),
    ("contact_backoff", math.inf, "contact_backoff must be a finite distance > 0 [m], got inf"),
    ("contact_backoff", math.nan, "contact_backoff must be a finite distance > 0 [m], got nan"),
    ("suspect_h", 1.5, "suspect_h must be a probability in [0, 1], got 1.5"),
    ("suspect_h", -0.01, "suspect_h must be a probability in [0, 1], got -0.01"),
    ("suspect_h", math.nan, "suspect_h must be a probability in [0, 1], got nan"),
    ("max_resumes", -1, "max_resumes must be an integer >= 0, got -1"),
])
def test_a_bad_contact_policy_value_is_refused_on_a_parameter_set_and_the_node_keeps_its_value(
        harness: Harness, name: str, value: object, why: str) -> None:
    """What ``ros2 param set /orchestrator NAME VALUE`` sends: the set_parameters service."""
    before = harness.node.get_parameter(name).value
    response = harness.call(SetParameters, f"/{names.ORCHESTRATOR_NODE}/set_parameters", SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    [result] = response.results
    assert not result.successful and result.reason == f"refused {name}={value!r}: {why}"
    assert "\n" not in result.reason
    assert harness.node.get_parameter(name).value == before
    harness.wait_for(lambda: any(s.status and s.status[0].level == DiagnosticStatus.ERROR
                                 and s.status[0].message == result.reason for s in harness.status),
                     timeout=5.0, what="the refusal on the status topic")
    accepted, trial = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=2))  # still serving
    assert accepted and trial is not None and json.loads(trial.record_json)["on_contact"] == "withdraw"


@pytest.mark.parametrize(("name", "value", "why"), [
    ("strategy", "greedy", "unknown strategy 'greedy'; known: "),
    ("regime", "foggy", "unknown trial regime 'foggy'; known: "),
    ("max_iterations", 0, "max_iterations must be in [1, 100], got 0"),
    ("max_iterations", 1000000, "max_iterations must be in [1, 100], got 1000000"),
    ("epsilon_min_fraction", 1.5, "epsilon_min_fraction must be in [0, 1], got 1.5"),
])
def test_a_goal_default_the_trial_could_not_use_is_refused_on_a_parameter_set(
        harness: Harness, name: str, value: object, why: str) -> None:
    before = harness.node.get_parameter(name).value
    response = harness.call(SetParameters, f"/{names.ORCHESTRATOR_NODE}/set_parameters", SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    [result] = response.results
    assert not result.successful and result.reason.startswith(f"refused {name}={value!r}: {why}")
    assert "\n" not in result.reason and harness.node.get_parameter(name).value == before
    harness.wait_for(lambda: any(s.status and s.status[0].level == DiagnosticStatus.ERROR
                                 and s.status[0].message == result.reason for s in harness.status),
                     timeout=5.0, what="the refusal on the status topic")


def test_goal_defaults_set_at_run_time_apply_from_the_next_trial(harness: Harness) -> None:
    """Every orchestrator parameter is read when a trial starts: no restart needed."""
    results = harness.node.set_parameters([Parameter("strategy", value="single"),
                                           Parameter("regime", value="miscalibrated"),
                                           Parameter("epsilon_min_fraction", value=0.8)])
    assert all(r.successful for r in results)
    accepted, result = harness.run(RunTrial.Goal(seed=3))  # strategy and regime left to the node
    assert accepted and result is not None
    record = json.loads(result.record_json)
    assert (record["strategy"], record["regime"]) == ("single", "miscalibrated")


def test_a_contact_policy_set_at_run_time_reaches_the_next_trial_s_record(harness: Harness) -> None:
    results = harness.node.set_parameters([Parameter("on_contact", value="replan_from_contact"),
                                           Parameter("max_replans_per_attempt", value=1),
                                           Parameter("contact_backoff", value=0.04)])
    assert all(r.successful for r in results)
    accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=2))
    assert accepted and result is not None
    record = json.loads(result.record_json)
    assert (record["on_contact"], record["max_replans_per_attempt"], record["contact_backoff_m"]) == (
        "replan_from_contact", 1, 0.04)
    assert (record["replans_total"], record["approach_contacts_total"], record["first_attempt_replans"]) == (0, 0, 0)


def test_the_suspicion_policy_set_at_run_time_reaches_the_next_trial_s_record(harness: Harness) -> None:
    results = harness.node.set_parameters([Parameter("suspect_h", value=0.02), Parameter("max_resumes", value=1)])
    assert all(r.successful for r in results)
    accepted, result = harness.run(RunTrial.Goal(seed=3, strategy="regrasp", max_iterations=2))
    assert accepted and result is not None
    record = json.loads(result.record_json)
    assert (record["suspect_h"], record["max_resumes"]) == (0.02, 1)
    assert (record["suspected_false_contacts_total"], record["resumes_total"]) == (0, 0)


@pytest.mark.parametrize(("name", "value", "why"), [
    ("on_contact", "always", "on_contact must be one of withdraw, replan_from_contact, got 'always'"),
    ("suspect_h", 2.0, "suspect_h must be a probability in [0, 1], got 2.0"),
    ("max_resumes", -2, "max_resumes must be an integer >= 0, got -2"),
    ("max_replans_per_attempt", -3, "max_replans_per_attempt must be an integer >= 0, got -3"),
    ("contact_backoff", math.nan, "contact_backoff must be a finite distance > 0 [m], got nan"),
    ("strategy", "greedy", "unknown strategy 'greedy'; known: single, regrasp, regrasp_ig, regrasp_lookahead"),
])
def test_a_bad_contact_policy_or_goal_default_is_refused_at_start_up_in_one_line(name: str, value: object, why: str) -> None:
    message = start_up_refusal(OrchestratorNode, [Parameter(name, value=value)])
    assert message == f"{names.ORCHESTRATOR_NODE}: refused at start-up: {why}"
