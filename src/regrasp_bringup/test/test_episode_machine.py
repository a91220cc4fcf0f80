"""The re-grasp loop's state machine, driven with fake replies (no ROS)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from regrasp_bringup.core import episode_machine as em
from regrasp_bringup.core.episode import pose_list
from regrasp_common.core.camera_mount import CameraMount
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.robot_model import build_robot_model
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trials import DEFAULT_REGIME, generate_trial, regime_config

CAMERA = CameraMount().optical_pose()
HOME = build_robot_model().home
ENV = em.Contact(link="palm", environment=True)
FINGER = em.Contact(link="index_distal", environment=False)


def make_machine(mug: Any, *, strategy: str = "regrasp_ig", max_iterations: int = 10,
                 clock: Callable[[], float] | None = None) -> em.EpisodeMachine:
    config, spec = em.trial_from_goal(seed=11, strategy=strategy, max_iterations=max_iterations,
                                      regime=DEFAULT_REGIME, object_name="mug", camera_true=CAMERA,
                                      epsilon_min_fraction=0.5)
    ticks = itertools.count()
    return em.EpisodeMachine(spec, config, mug, options=em.EpisodeOptions(record_particles=3),
                             clock=clock or (lambda: float(next(ticks))))


class FakeGraph:
    """Answers each request like the nodes would; ``approach``/``grasp`` script the attempts."""

    def __init__(self, approach: list[em.MotionReply], grasp: list[em.HandReply], *, plan_ok: bool = True,
                 retreat_ok: bool = True, plan: Callable[[em.PlanGrasp], em.PlanReply] | None = None) -> None:
        self.approach, self.grasp = list(approach), list(grasp)
        self.plan = plan
        self.plan_ok, self.retreat_ok = plan_ok, retreat_ok
        self.requests: list[em.Request] = []
        self.stamp = 100
        self.truth: Pose | None = None

    def answer(self, request: em.Request) -> Any:
        self.requests.append(request)
        match request:
            case em.ConfigureNode():
                return em.CallReply(success=True)
            case em.SetUpSim():
                self.truth = request.object_pose
                return em.SetUpReply(success=True, object_pose=request.object_pose)
            case em.AwaitTruth():
                return em.TruthReply(stamp_ns=self.stamp)
            case em.SamplePoses():
                return em.SamplesReply(success=True, count=4, scores=(1.0,) * 4, rms=(0.001,) * 4, samples="poses")
            case em.InitBelief() | em.UpdateBelief():
                self.stamp += 10
                cls = em.InitReply if isinstance(request, em.InitBelief) else em.UpdateReply
                extra = {} if cls is em.InitReply else {"updated": True, "ess": 420.0}
                return cls(success=True, belief_stamp_ns=self.stamp, **extra)
            case em.AwaitBelief():
                assert self.truth is not None
                off = Pose(self.truth.position + np.array([0.05, 0.0, 0.0]), self.truth.quaternion)
                return em.BeliefReply(estimate=off, particles=np.array([pose_list(off)] * 5), hypotheses=[off, self.truth])
            case em.PlanGrasp():
                if not self.plan_ok:
                    return em.PlanReply(success=False, message="no IK for any hypothesis", plan_time_s=0.3)
                if self.plan is not None:
                    return self.plan(request)
                return em.PlanReply(success=True, plan_time_s=0.2, costs={"mean_jbar": 0.4}, approach="approach",
                                    grasp="grasp", approach_points=30, grasp_points=5, approach_end_q=HOME)
            case em.ExecuteMotion() if request.guarded:
                return self.approach.pop(0)
            case em.ExecuteMotion():
                return em.MotionReply(outcome=em.COMPLETED, stop_state="after retreat", stop_q=HOME)
            case em.MoveHand() if request.open:
                return em.HandReply(success=True, final_state="opened")
            case em.MoveHand():
                return self.grasp.pop(0)
            case em.PlanRetreat():
                if not self.retreat_ok:
                    return em.RetreatPlanReply(success=False, message="start in collision")
                return em.RetreatPlanReply(success=True, trajectory="retreat")
            case em.ResetRobot():
                return em.CallReply(success=True)
        raise AssertionError(f"unexpected request {request}")

    def run(self, machine: em.EpisodeMachine) -> em.EpisodeMachine:
        request = machine.start()
        while request is not None:
            request = machine.advance(self.answer(request))
        assert machine.done and machine.pending is None
        return machine

    def kinds(self) -> list[str]:
        return [type(r).__name__ + ("(open)" if getattr(r, "open", False) else "") for r in self.requests]


COMPLETED = em.MotionReply(outcome=em.COMPLETED, fraction=1.0, stop_q=HOME)
TOUCHED = em.MotionReply(outcome=em.CONTACT, fraction=0.6, contacts=(FINGER,), stop_state="stop", stop_q=HOME,
                         contact_payload="felt", executed_path="path")
TABLE = em.MotionReply(outcome=em.CONTACT, fraction=0.5, contacts=(ENV,), stop_state="stop", stop_q=HOME,
                       contact_payload="table", executed_path="path")
GOOD = em.HandReply(success=True, force_closure=True, epsilon=0.08, epsilon_nominal=0.1, contacts=(FINGER,))
WEAK = em.HandReply(success=True, force_closure=True, epsilon=0.02, epsilon_nominal=0.1, contacts=(FINGER,),
                    contact_payload="grasp contacts", final_state="closed")


def test_success_on_the_first_attempt(mug: Any) -> None:
    graph = FakeGraph([COMPLETED], [GOOD])
    machine = graph.run(make_machine(mug))
    record = machine.record
    assert record.success and record.failure_reason == "" and record.iterations == 1
    assert graph.kinds() == ["ConfigureNode"] * 3 + ["SetUpSim", "AwaitTruth", "SamplePoses", "InitBelief",
                                                      "AwaitBelief", "PlanGrasp", "ExecuteMotion", "MoveHand"]
    configure = [r for r in graph.requests if isinstance(r, em.ConfigureNode)]
    assert [r.node for r in configure] == ["perception", "belief", "planner"]
    assert configure[0].camera_believed is not None and configure[1].camera_believed is None
    init = next(r for r in graph.requests if isinstance(r, em.InitBelief))
    assert init.rms == (0.001,) * 4 and init.samples == "poses"  # the fit residuals reach the belief
    # the regime's stated calibration accuracy (not the trial's error) reaches the belief
    assert init.calibration_position_std == regime_config(DEFAULT_REGIME).calibration_position_std
    plan = next(r for r in graph.requests if isinstance(r, em.PlanGrasp))
    assert plan.start_state is None and plan.belief_min_stamp_ns == 110 and plan.mode == "regrasp_ig"
    it = record.iteration_log[0]
    assert it.belief_linear_error_m == pytest.approx(0.05) and record.initial_linear_error_m == pytest.approx(0.05)
    assert len(it.particles) == 3 and len(it.p1) == 7 and it.approach_remaining_m == pytest.approx(0.0)
    assert record.epsilon_min == pytest.approx(0.05) and record.final_linear_error_m == pytest.approx(0.05)
    assert record.regime == DEFAULT_REGIME and record.wall_time_s > 0.0
    assert machine.state == "DONE"


def test_approach_contact_updates_retreats_and_replans(mug: Any) -> None:
    graph = FakeGraph([TOUCHED, COMPLETED], [GOOD])
    record = graph.run(make_machine(mug)).record
    assert record.success and record.iterations == 2
    assert graph.kinds() == (["ConfigureNode"] * 3 + ["SetUpSim", "AwaitTruth", "SamplePoses", "InitBelief"]
                             + ["AwaitBelief", "PlanGrasp", "ExecuteMotion", "UpdateBelief", "MoveHand(open)",
                                "PlanRetreat", "ExecuteMotion"]
                             + ["AwaitBelief", "PlanGrasp", "ExecuteMotion", "MoveHand"])
    update = next(r for r in graph.requests if isinstance(r, em.UpdateBelief))
    assert (update.contacts, update.stop_state, update.executed_path) == ("felt", "stop", "path")
    retreat = next(r for r in graph.requests if isinstance(r, em.PlanRetreat))
    assert retreat.start_state == "opened"  # from where the hand opened, not a stale joint state
    plans = [r for r in graph.requests if isinstance(r, em.PlanGrasp)]
    assert plans[1].start_state == "after retreat" and plans[1].belief_min_stamp_ns == 120
    first = record.iteration_log[0]
    assert first.approach_outcome == "contact" and first.contacts == ["index_distal"]
    assert first.belief_updated and first.ess == 420.0 and first.retreat == "planned"
    assert not first.environment_contact


def test_environment_contact_skips_the_update(mug: Any) -> None:
    graph = FakeGraph([TABLE, COMPLETED], [GOOD])
    record = graph.run(make_machine(mug)).record
    assert record.success and record.iterations == 2
    assert not any(isinstance(r, em.UpdateBelief) for r in graph.requests)
    first = record.iteration_log[0]
    assert first.environment_contact and not first.belief_updated and "skipped" in first.update_message
    plans = [r for r in graph.requests if isinstance(r, em.PlanGrasp)]
    assert plans[1].belief_min_stamp_ns == plans[0].belief_min_stamp_ns  # same belief as before


def test_a_weak_grasp_updates_with_the_grasp_contacts_and_the_approach_path(mug: Any) -> None:
    swept = em.MotionReply(outcome=em.COMPLETED, fraction=1.0, stop_q=HOME, executed_path="approach path")
    graph = FakeGraph([swept, COMPLETED], [WEAK, GOOD])
    record = graph.run(make_machine(mug)).record
    assert record.success and record.iterations == 2
    update = next(r for r in graph.requests if isinstance(r, em.UpdateBelief))
    assert (update.contacts, update.stop_state, update.executed_path) == ("grasp contacts", "closed",
                                                                           "approach path")
    first = record.iteration_log[0]
    assert first.grasp_closed and first.epsilon == 0.02 and first.force_closure


def test_the_iteration_cap_ends_the_trial(mug: Any) -> None:
    graph = FakeGraph([TOUCHED] * 3, [])
    record = graph.run(make_machine(mug, max_iterations=3)).record
    assert not record.success and record.iterations == 3
    assert record.failure_reason.startswith("max_iterations: unexpected contact on the approach (index_distal)")
    assert sum(isinstance(r, em.UpdateBelief) for r in graph.requests) == 2  # none after the last attempt
    assert isinstance(graph.requests[-1], em.ExecuteMotion)


def test_single_gives_up_after_one_attempt_with_the_plain_cost(mug: Any) -> None:
    graph = FakeGraph([COMPLETED], [WEAK])
    record = graph.run(make_machine(mug, strategy="single")).record
    assert not record.success and record.iterations == 1
    assert record.failure_reason.startswith("single attempt failed: grasp without force closure")
    assert next(r for r in graph.requests if isinstance(r, em.PlanGrasp)).mode == "regrasp"


def test_planner_failure_ends_the_trial_with_its_message(mug: Any) -> None:
    graph = FakeGraph([], [], plan_ok=False)
    record = graph.run(make_machine(mug)).record
    assert record.failure_reason == "plan_failed: no IK for any hypothesis" and record.iterations == 0
    assert record.iteration_log[0].plan_time_s == 0.3


def test_a_failed_retreat_plan_resets_the_robot_and_replans_from_home(mug: Any) -> None:
    graph = FakeGraph([TOUCHED, COMPLETED], [GOOD], retreat_ok=False)
    record = graph.run(make_machine(mug)).record
    assert record.success
    assert any(isinstance(r, em.ResetRobot) for r in graph.requests)
    assert record.iteration_log[0].retreat == "reset (retreat plan failed: start in collision)"
    assert [r for r in graph.requests if isinstance(r, em.PlanGrasp)][1].start_state is None


@pytest.mark.parametrize("step", [0, 5, 9])
def test_a_timeout_ends_the_trial_with_the_call_named(mug: Any, step: int) -> None:
    """The node reports a missing answer with ``fail``; the machine stops asking."""
    machine = make_machine(mug)
    graph = FakeGraph([TOUCHED], [GOOD])
    request = machine.start()
    for _ in range(step):
        assert request is not None
        request = machine.advance(graph.answer(request))
    assert request is not None
    machine.fail(f"timeout: {request.what}")
    assert machine.done and machine.pending is None and machine.state == "DONE"
    assert machine.record.failure_reason == f"timeout: {request.what}"
    with pytest.raises(em.ProtocolError):
        machine.advance(graph.answer(request))


def test_a_reply_of_the_wrong_kind_is_a_protocol_error(mug: Any) -> None:
    machine = make_machine(mug)
    machine.start()
    with pytest.raises(em.ProtocolError, match="perception/set_parameters expects a CallReply"):
        machine.advance(em.TruthReply(stamp_ns=1))


def test_cancel_ends_the_trial(mug: Any) -> None:
    machine = make_machine(mug)
    machine.start()
    machine.cancel()
    assert machine.done and machine.canceled and machine.record.failure_reason == "canceled"


def test_setup_and_perception_failures_name_the_node(mug: Any) -> None:
    machine = make_machine(mug)
    request = machine.start()
    assert machine.advance(em.CallReply(success=False, message="camera_xyz must have 3 values")) is None
    assert machine.record.failure_reason == "setup: perception refused parameters: camera_xyz must have 3 values"
    machine = make_machine(mug)
    graph = FakeGraph([], [])
    request = machine.start()
    while not isinstance(request, em.SamplePoses):
        request = machine.advance(graph.answer(request))
    assert machine.advance(em.SamplesReply(success=True, count=0)) is None
    assert machine.record.failure_reason == "perception: no pose samples"


def test_trial_from_goal_validates_and_applies_overrides() -> None:
    config, spec = em.trial_from_goal(seed=3, strategy="regrasp", max_iterations=4, regime=DEFAULT_REGIME,
                                      object_name="mug", camera_true=CAMERA, epsilon_min_fraction=0.5,
                                      overrides={"x_range": (0.6, 0.6), "depth_noise_std": 0.002})
    assert config.max_iterations == 4 and spec.object_xy[0] == 0.6 and spec.depth_noise_std == 0.002
    assert spec.regime == DEFAULT_REGIME
    expected = dataclasses.replace(regime_config(DEFAULT_REGIME), x_range=(0.6, 0.6), depth_noise_std=0.002)
    assert spec == generate_trial(-1, 3, CAMERA, expected)
    kwargs = dict(object_name="mug", camera_true=CAMERA, epsilon_min_fraction=0.5)
    for bad, match in ((dict(seed=-1, strategy="regrasp", max_iterations=1, regime=DEFAULT_REGIME), "seed"),
                       (dict(seed=1, strategy="greedy", max_iterations=1, regime=DEFAULT_REGIME), "strategy"),
                       (dict(seed=1, strategy="regrasp", max_iterations=1000, regime=DEFAULT_REGIME),
                        "max_iterations"),
                       (dict(seed=1, strategy="regrasp", max_iterations=1, regime="foggy"), "regime 'foggy'")):
        with pytest.raises(InvalidInputError, match=match):
            em.trial_from_goal(**bad, **kwargs)  # type: ignore[arg-type]


def test_the_palm_gap_is_nan_when_unknown_and_zero_at_the_end() -> None:
    assert math.isnan(em.palm_gap(None, HOME))
    assert em.palm_gap(HOME, HOME) == 0.0
    moved = HOME.copy()
    moved[1] += 0.2
    assert 0.0 < em.palm_gap(moved, HOME) < 1.0



# -- graded contact (issue #13 item 6) --------------------------------------------------
def entry_plan(entry_time: float, *, duration: float = 10.0) -> Callable[[em.PlanGrasp], em.PlanReply]:
    """A planner whose approach lasts ``duration`` s with its guarded entry from ``entry_time``."""
    def plan(_request: em.PlanGrasp) -> em.PlanReply:
        return em.PlanReply(success=True, plan_time_s=0.2, approach="approach", grasp="grasp", approach_points=30,
                            grasp_points=5, approach_end_q=HOME, approach_duration_s=duration,
                            entry_time_s=entry_time)
    return plan


LATE_TOUCH = dataclasses.replace(TOUCHED, fraction=0.95, contact_payload="entry contact", stop_state="at entry",
                                 executed_path="entry path")


def make_graded(mug: Any, graded: bool, **kwargs: Any) -> em.EpisodeMachine:
    config, spec = em.trial_from_goal(seed=11, strategy="regrasp_ig", max_iterations=10, regime=DEFAULT_REGIME,
                                      object_name="mug", camera_true=CAMERA, epsilon_min_fraction=0.5,
                                      graded_contact=graded)
    ticks = itertools.count()
    return em.EpisodeMachine(spec, config, mug, options=em.EpisodeOptions(record_particles=3),
                             clock=lambda: float(next(ticks)), **kwargs)


def test_graded_contact_on_the_entry_closes_the_hand_after_updating_the_belief(mug: Any) -> None:
    graph = FakeGraph([LATE_TOUCH], [GOOD], plan=entry_plan(9.0))
    record = graph.run(make_graded(mug, True)).record
    assert record.success and record.iterations == 1 and record.graded_contact is True
    assert graph.kinds()[-4:] == ["PlanGrasp", "ExecuteMotion", "UpdateBelief", "MoveHand"]
    update = next(r for r in graph.requests if isinstance(r, em.UpdateBelief))
    assert (update.contacts, update.stop_state, update.executed_path) == ("entry contact", "at entry", "entry path")
    it = record.iteration_log[0]
    assert it.graded_contact and it.entry_contacts == ["index_distal"] and it.entry_ess == 420.0
    assert it.entry_time_s == 9.0 and it.approach_stop_time_s == pytest.approx(9.5) and it.belief_updated


def test_graded_contact_off_replans_as_before(mug: Any) -> None:
    graph = FakeGraph([LATE_TOUCH, COMPLETED], [GOOD], plan=entry_plan(9.0))
    record = graph.run(make_graded(mug, False)).record
    assert record.success and record.iterations == 2 and record.graded_contact is False
    assert not record.iteration_log[0].graded_contact
    assert graph.kinds()[-10:] == ["PlanGrasp", "ExecuteMotion", "UpdateBelief", "MoveHand(open)", "PlanRetreat",
                                   "ExecuteMotion", "AwaitBelief", "PlanGrasp", "ExecuteMotion", "MoveHand"]


@pytest.mark.parametrize(("entry", "reply", "why"), [
    (0.0, LATE_TOUCH, "the planner gave no entry time"),
    (9.8, LATE_TOUCH, "the contact came before the entry"),
    (9.0, dataclasses.replace(LATE_TOUCH, contacts=(ENV,)), "an environment contact"),
    (9.0, dataclasses.replace(LATE_TOUCH, outcome=em.TRACKING_ERROR), "a tracking error is no contact"),
])
def test_graded_contact_needs_an_object_contact_after_a_known_entry(mug: Any, entry: float, reply: em.MotionReply,
                                                                    why: str) -> None:
    graph = FakeGraph([reply, COMPLETED], [GOOD], plan=entry_plan(entry))
    record = graph.run(make_graded(mug, True)).record
    assert record.iterations == 2 and not record.iteration_log[0].graded_contact, why
    assert "PlanRetreat" in graph.kinds(), why


def test_a_failed_graded_grasp_updates_with_the_grasp_and_replans_without_the_path_twice(mug: Any) -> None:
    graph = FakeGraph([LATE_TOUCH, COMPLETED], [WEAK, GOOD], plan=entry_plan(9.0))
    record = graph.run(make_graded(mug, True)).record
    assert record.success and record.iterations == 2
    updates = [r for r in graph.requests if isinstance(r, em.UpdateBelief)]
    assert [(u.contacts, u.stop_state, u.executed_path) for u in updates] == [
        ("entry contact", "at entry", "entry path"), ("grasp contacts", "closed", None)]
    it = record.iteration_log[0]
    assert it.graded_contact and it.grasp_closed and it.epsilon == 0.02 and it.retreat == "planned"


# -- never re-issue an approach that hit the environment -------------------------------
def fixed_plans(*approaches: np.ndarray) -> Callable[[em.PlanGrasp], em.PlanReply]:
    """A deterministic planner: the approach is a function of the start (None = home, else the retreat end)."""
    def plan(request: em.PlanGrasp) -> em.PlanReply:
        q = approaches[0] if request.start_state is None else approaches[1]
        return em.PlanReply(success=True, plan_time_s=0.2, approach="approach", grasp="grasp",
                            approach_points=len(q), grasp_points=5, approach_end_q=q[-1], approach_q=q)
    return plan


PATH_A = np.tile(HOME, (4, 1))
PATH_B = PATH_A + np.linspace(0.0, 0.3, 4)[:, None]


def test_an_approach_that_hit_the_environment_is_never_reissued(mug: Any) -> None:
    # From home the planner gives A (touches the object), from any retreat end B (hits an occluder).
    graph = FakeGraph([TOUCHED, TABLE, TABLE], [], plan=fixed_plans(PATH_A, PATH_B))
    record = graph.run(make_machine(mug)).record
    assert not record.success
    assert record.failure_reason == ("environment_contact_repeated: the plan repeats the approach of iteration 4, "
                                     "which hit the environment; from home too, nothing left to vary")
    log = record.iteration_log
    # 1: A from home, object contact; 2: B from the retreat end, environment; 3: B again -> not executed,
    # reset home; 4: A from home (it only touched the object before) runs, environment this time;
    # 5: B from the retreat end again -> reset; 6: A from home hit the environment in 4 -> give up.
    outcomes = [(it.approach_outcome, it.repeated_approach) for it in log]
    assert outcomes == [("contact", 0), ("contact", 0), ("not_executed", 2), ("contact", 0), ("not_executed", 2),
                        ("not_executed", 4)]
    assert log[2].retreat.startswith("reset (the plan repeats the approach of iteration 2")
    assert sum(isinstance(r, em.ResetRobot) for r in graph.requests) == 2
    guarded = [r for r in graph.requests if isinstance(r, em.ExecuteMotion) and r.guarded]
    assert len(guarded) == 3  # no approach was executed twice after it hit the environment


def test_from_home_a_repeated_approach_ends_the_trial_at_once(mug: Any) -> None:
    # A failed retreat resets home, where the planner gives the approach that just hit the table.
    graph = FakeGraph([TABLE], [], plan=fixed_plans(PATH_A, PATH_A), retreat_ok=False)
    record = graph.run(make_machine(mug)).record
    assert record.failure_reason == ("environment_contact_repeated: the plan repeats the approach of iteration 1, "
                                     "which hit the environment; from home too, nothing left to vary")
    assert record.iterations == 2 and record.iteration_log[1].approach_outcome == "not_executed"


def test_a_different_approach_after_an_environment_contact_runs(mug: Any) -> None:
    graph = FakeGraph([TABLE, COMPLETED], [GOOD], plan=fixed_plans(PATH_A, PATH_B))
    record = graph.run(make_machine(mug)).record
    assert record.success and record.iterations == 2 and record.iteration_log[1].repeated_approach == 0


def test_same_approach_compares_shape_and_tolerance() -> None:
    assert em.same_approach(PATH_A, PATH_A + 5e-4)
    assert not em.same_approach(PATH_A, PATH_A + 2e-3)
    assert not em.same_approach(PATH_A, PATH_A[:3])
    assert not em.same_approach(None, PATH_A)
