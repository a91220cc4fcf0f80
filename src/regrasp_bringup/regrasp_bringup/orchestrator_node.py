"""``orchestrator_node``: the re-grasp loop as a timer-driven state machine (DESIGN.md §1).

It talks to the other nodes only through their services and actions, each call with a
timeout: set up the trial (sim + the camera extrinsic perception believes), sense (pose
samples), initialise the belief, then per attempt plan → guarded approach → grasp →
evaluate; after an unexpected contact or a grasp below ε_min it updates the belief with
what the hand felt, retreats (open, lift, home) and re-plans.

The orchestrator is also the experiment's evaluator: it reads the sim's ground truth to
*record* belief errors. Nothing it reads from the truth is ever sent to perception, the
belief or the planner.

Nothing blocks the executor: each state sends one asynchronous request and a wall-clock
timer polls ``future.done()`` (STYLE.md; never ``spin_until_future_complete`` inside
the graph).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped, PoseWithCovarianceStamped
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from regrasp_bringup.core.episode import (IterationRecord, LoopConfig, Next, TrialRecord, pose_errors,
                                          pose_list, subsample)
from regrasp_bringup.core.trials import TrialConfig, TrialSpec, belief_seed, generate_trial
from regrasp_common import conversions as cv
from regrasp_common.action_client import LockedActionClient
from regrasp_common import names, qos
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.object_model import load_object
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.robot_model import PALM_LINK, build_robot_model
from regrasp_common.core.se3 import Pose
from regrasp_common.ros_main import run_node
from regrasp_common.ros_params import declare
from regrasp_common.ros_status import StatusReporter
from regrasp_interfaces.action import CloseHand, ExecuteTrajectory, PlanGrasp, RunTrial
from regrasp_interfaces.srv import InitBelief, PlanRetreat, SamplePoses, SetupTrial, UpdateBelief
from regrasp_sim.core.camera import CameraConfig

_OUTCOMES = {v: k[len("OUTCOME_"):].lower() for k, v in vars(ExecuteTrajectory.Result).items()
             if k.startswith("OUTCOME_")}
_TICK = 0.02  # [s] wall


class TrialFailed(Exception):
    """Ends the trial with ``reason`` (recorded as failure_reason)."""


@dataclass
class _Pending:
    what: str
    future: Any
    deadline: float
    on_done: Callable[[Any], None]
    goal_timeout: float = 0.0
    """For actions: once the goal is accepted, the deadline of its result."""
    stage: str = "call"
    """``call`` (service or goal request) or ``result`` (action result)."""


class OrchestratorNode(Node):  # type: ignore[misc]
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.ORCHESTRATOR_NODE, **kwargs)
        self._declare_parameters()
        self.status = StatusReporter(self)
        self._lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._episode: Episode | None = None

        # The timer that sends requests and every client that receives their answers share one
        # mutually exclusive group: rclpy's action client drops a goal response that arrives
        # while send_goal_async is still registering it on another thread ("Ignoring
        # unexpected goal response", ros2/rclpy#1123; measured here: a trial timed out on it).
        clients = MutuallyExclusiveCallbackGroup()
        topics = ReentrantCallbackGroup()
        self.c_setup = self.create_client(SetupTrial, names.SIM_SETUP_TRIAL, callback_group=clients)
        self.c_reset_robot = self.create_client(Trigger, names.SIM_RESET_ROBOT, callback_group=clients)
        self.c_sample = self.create_client(SamplePoses, names.PERCEPTION_SAMPLE, callback_group=clients)
        self.c_init = self.create_client(InitBelief, names.BELIEF_INIT, callback_group=clients)
        self.c_update = self.create_client(UpdateBelief, names.BELIEF_UPDATE, callback_group=clients)
        self.c_retreat = self.create_client(PlanRetreat, names.PLAN_RETREAT, callback_group=clients)
        self.c_params = {node: self.create_client(SetParameters, f"/{node}/set_parameters", callback_group=clients)
                         for node in (names.PERCEPTION_NODE, names.BELIEF_NODE, names.PLANNER_NODE)}
        self.a_plan = LockedActionClient(self, PlanGrasp, names.PLAN_GRASP, callback_group=clients)
        self.a_execute = LockedActionClient(self, ExecuteTrajectory, names.EXECUTE_TRAJECTORY, callback_group=clients)
        self.a_close = LockedActionClient(self, CloseHand, names.CLOSE_HAND, callback_group=clients)

        for topic, msg_type, profile in ((names.JOINT_STATES, JointState, qos.COMMANDS),
                                         (names.BELIEF_ESTIMATE, PoseWithCovarianceStamped, qos.LATCHED),
                                         (names.BELIEF_PARTICLES, PoseArray, qos.LATCHED),
                                         (names.BELIEF_HYPOTHESES, PoseArray, qos.LATCHED),
                                         (names.GROUND_TRUTH_OBJECT_POSE, PoseStamped, qos.LATCHED)):
            self.create_subscription(msg_type, topic, self._store(topic), profile, callback_group=topics)

        self._server = ActionServer(self, RunTrial, names.RUN_TRIAL, execute_callback=self._run_trial,
                                    goal_callback=self._accept_one, cancel_callback=lambda _g: CancelResponse.ACCEPT,
                                    callback_group=ReentrantCallbackGroup())
        # Wall clock: timeouts must fire even when the sim (and /clock) has stopped.
        self._timer = self.create_timer(_TICK, self._tick, callback_group=clients,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.status.ok("idle: waiting for a run_trial goal", state="IDLE")

    # -- parameters ---------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        camera = CameraConfig().optical_pose()
        self.p_strategy = d("strategy", "regrasp_ig", "default strategy when a goal leaves it empty")
        self.p_max_iterations = d("max_iterations", 10, "attempts before a trial fails (goal 0 = this)",
                                  value_range=(1, 100))
        self.p_eps_fraction = d("epsilon_min_fraction", 0.5,
                                "success needs force closure and epsilon >= this x the nominal epsilon of the "
                                "same grasp at the true pose", value_range=(0.0, 1.0))
        self.p_object = d("object", "mug", "object of every trial (shipped name or a user object yaml/mesh)")
        self.p_x_range = d("object_x_range", [0.55, 0.65], "true object x is drawn from [low, high] [m]")
        self.p_y_range = d("object_y_range", [-0.08, 0.08], "true object y is drawn from [low, high] [m]")
        self.p_yaw_range = d("object_yaw_range", [-math.pi, math.pi], "true object yaw range [rad]")
        self.p_depth_noise = d("depth_noise_std", 0.001, "depth noise of the sim camera [m]", value_range=(0.0, 0.05))
        self.p_induced = d("induced_error_range", [0.04, 0.07],
                           "object-position error the camera miscalibration causes, drawn from [low, high] [m]")
        self.p_cam_rot = d("camera_rotation_range_deg", [0.5, 2.0],
                           "angle of the believed camera rotation about its centre [deg]")
        self.p_camera_xyz = d("camera_true_xyz", camera.position.tolist(),
                              "true optical-frame origin of the sim camera (evaluator's knowledge) [m]")
        self.p_camera_quat = d("camera_true_quat_xyzw", camera.quaternion.tolist(),
                               "true optical-frame orientation of the sim camera (evaluator's knowledge)")
        self.p_num_fits = d("num_fits", 50, "pose samples requested from perception", value_range=(1, 1000))
        self.p_record_particles = d("record_particles", 100, "particles kept per iteration in the record",
                                    value_range=(0, 10000))
        self.p_plan_budget = d("plan_time_budget", 10.0, "planner time budget per plan [s]", value_range=(0.1, 600.0))
        self.p_timeout_setup = d("timeout_setup", 120.0, "sim set-up call timeout [s, wall]", value_range=(1.0, 3600.0))
        self.p_timeout_sense = d("timeout_sense", 60.0, "perception call timeout [s, wall]", value_range=(1.0, 3600.0))
        self.p_timeout_belief = d("timeout_belief", 30.0, "belief call timeout [s, wall]", value_range=(1.0, 3600.0))
        self.p_timeout_motion = d("timeout_motion", 300.0, "execute/close-hand timeout [s, wall]",
                                  value_range=(1.0, 3600.0))
        self.p_timeout_connect = d("timeout_connect", 30.0, "wait for a service/action server to appear [s, wall]",
                                   value_range=(0.1, 600.0))
        self.p_lift = d("retreat_lift", 0.0, "lift of the retreat [m]; 0 = the planner's default",
                        value_range=(0.0, 0.5))

    def trial_config(self) -> TrialConfig:
        return TrialConfig(object_name=self.p_object, x_range=tuple(self.p_x_range),
                           y_range=tuple(self.p_y_range), yaw_range=tuple(self.p_yaw_range),
                           depth_noise_std=self.p_depth_noise, induced_error_range=tuple(self.p_induced),
                           camera_rotation_range_deg=tuple(self.p_cam_rot))

    def camera_true(self) -> Pose:
        return Pose(np.asarray(self.p_camera_xyz, float), np.asarray(self.p_camera_quat, float))

    # -- topics -------------------------------------------------------------------------
    def _store(self, topic: str) -> Callable[[Any], None]:
        def store(msg: Any) -> None:
            with self._lock:
                self._latest[topic] = msg
                self._counts[topic] = self._counts.get(topic, 0) + 1
        return store

    def count(self, topic: str) -> int:
        with self._lock:
            return self._counts.get(topic, 0)

    def latest(self, topic: str) -> Any:
        with self._lock:
            return self._latest.get(topic)

    # -- the action ---------------------------------------------------------------------
    def _accept_one(self, _goal: Any) -> GoalResponse:
        return GoalResponse.REJECT if self._episode is not None else GoalResponse.ACCEPT

    def _run_trial(self, goal_handle: Any) -> RunTrial.Result:
        goal = goal_handle.request
        result = RunTrial.Result()
        try:
            config = LoopConfig(strategy=goal.strategy or self.p_strategy,
                                max_iterations=int(goal.max_iterations or self.p_max_iterations),
                                epsilon_min_fraction=self.p_eps_fraction)
            spec = generate_trial(-1, int(goal.seed), self.camera_true(), self.trial_config())
        except InvalidInputError as exc:
            self.status.error(f"rejected run_trial: {exc}")
            goal_handle.abort()
            result.failure_reason = f"invalid goal: {exc}"
            return result
        episode = Episode(self, spec, config)
        with self._lock:
            self._episode = episode
        try:
            last_feedback = ""
            while not episode.done.wait(0.1):
                # Shutting down (SIGINT/SIGTERM): the timer no longer ticks, so end the trial here,
                # or this callback would keep the executor from shutting down.
                if goal_handle.is_cancel_requested or not self.context.ok():
                    episode.cancel()
                state = f"{episode.iteration}:{episode.state}"
                if state != last_feedback:
                    goal_handle.publish_feedback(RunTrial.Feedback(iteration=episode.iteration, state=episode.state,
                                                                   message=episode.last_message))
                    last_feedback = state
        finally:
            with self._lock:
                self._episode = None
        record = episode.record.as_dict()
        result.success = bool(record["success"])
        result.iterations = int(record["iterations"])  # type: ignore[call-overload]
        result.failure_reason = episode.record.failure_reason
        result.record_json = json.dumps(record, default=_json_default)
        try:
            if episode.canceled and goal_handle.is_cancel_requested:
                goal_handle.canceled()
            elif episode.canceled:
                goal_handle.abort()
            else:
                goal_handle.succeed()
        except Exception as exc:  # shutting down: the goal handle may be gone with the context
            self.get_logger().warning(f"could not finish the run_trial goal: {exc!r}")
        return result

    def _tick(self) -> None:
        episode = self._episode
        if episode is not None:
            episode.tick()


class Episode:
    """One trial's state machine. ``tick()`` is called from the node's timer only."""

    def __init__(self, node: OrchestratorNode, spec: TrialSpec, config: LoopConfig) -> None:
        self.node, self.spec, self.config = node, spec, config
        self.object_model = load_object(spec.object_name)
        self.record = TrialRecord(trial=spec.trial, seed=spec.seed, strategy=config.strategy,
                                  object=self.object_model.name, params=spec.params())
        self.rng = np.random.default_rng(spec.seed)
        self.done = threading.Event()
        self.canceled = False
        self.state = "SETUP"
        self.last_message = ""
        self.iteration = 0
        self.started = time.monotonic()
        self.truth: Pose | None = None
        self.belief_stamp: Any = None
        self.state_stamp: Any = None
        """Sim time at the end of the sim's last job (lockstep: its final /joint_states has this stamp)."""
        self.plan: PlanGrasp.Result | None = None
        self.approach_path: Any = None
        self._pending: _Pending | None = None
        self._truth_before: PoseStamped | None = None
        self._next: Callable[[], None] | None = self._set_parameters
        self._waiting: tuple[str, Callable[[], bool], float, Callable[[], None]] | None = None

    # -- machinery ----------------------------------------------------------------------
    def tick(self) -> None:
        if self.done.is_set():
            return
        try:
            if self._pending is not None:
                self._poll()
            elif self._waiting is not None:
                what, ready, deadline, then = self._waiting
                if ready():
                    self._waiting = None
                    then()
                elif time.monotonic() > deadline:
                    raise TrialFailed(f"timeout: {what}")
            elif self._next is not None:
                step, self._next = self._next, None
                step()
        except TrialFailed as exc:
            self.finish(False, str(exc))
        except Exception as exc:  # a bug must end the trial with a reason, not hang it
            self.node.get_logger().error(f"orchestrator bug in state {self.state}: {exc!r}")
            self.finish(False, f"internal error in {self.state}: {exc!r}")

    def _poll(self) -> None:
        pending = self._pending
        assert pending is not None
        if pending.future.done():
            value = pending.future.result()
            if pending.stage == "call" and pending.goal_timeout > 0.0:  # an action's goal response
                if value is None or not value.accepted:
                    raise TrialFailed(f"{pending.what}: goal rejected")
                pending.future = value.get_result_async()
                pending.stage = "result"
                pending.deadline = time.monotonic() + pending.goal_timeout
                return
            self._pending = None
            if value is None:
                raise TrialFailed(f"{pending.what}: no response")
            pending.on_done(value.result if pending.stage == "result" else value)
        elif time.monotonic() > pending.deadline:
            self._pending = None
            raise TrialFailed(f"timeout: {pending.what}")

    def enter(self, state: str, message: str = "") -> None:
        self.state, self.last_message = state, message
        self.node.status.ok(f"trial seed {self.spec.seed} [{self.config.strategy}] iteration {self.iteration}: "
                            f"{state}{' — ' + message if message else ''}", state=state, iteration=self.iteration,
                            strategy=self.config.strategy, seed=self.spec.seed)

    def call(self, what: str, client: Any, request: Any, timeout: float, on_done: Callable[[Any], None]) -> None:
        deadline = time.monotonic() + self.node.p_timeout_connect

        def send() -> None:
            self._pending = _Pending(what, client.call_async(request), time.monotonic() + timeout, on_done)

        self.wait_for(f"{what} service", client.service_is_ready, deadline, send)

    def send_goal(self, what: str, client: LockedActionClient, goal: Any, timeout: float,
                  on_done: Callable[[Any], None]) -> None:
        deadline = time.monotonic() + self.node.p_timeout_connect

        def send() -> None:
            self._pending = _Pending(what, client.send_goal_async(goal), time.monotonic() + 30.0, on_done,
                                     goal_timeout=timeout)

        self.wait_for(f"{what} action server", client.server_is_ready, deadline, send)

    def wait_for(self, what: str, ready: Callable[[], bool], deadline: float, then: Callable[[], None]) -> None:
        self._waiting = (what, ready, deadline, then)

    def cancel(self) -> None:
        self.canceled = True
        self.finish(False, "canceled")

    def finish(self, success: bool, reason: str) -> None:
        if self.done.is_set():
            return
        record = self.record
        record.success, record.failure_reason = success, "" if success else reason
        record.wall_time_s = time.monotonic() - self.started
        estimate = self.node.latest(names.BELIEF_ESTIMATE)
        if estimate is not None and self.truth is not None and self.belief_stamp is not None:
            linear, _, angular = pose_errors(cv.pose_from_ros(estimate.pose.pose), self.truth,
                                             self.object_model.symmetry)
            record.final_linear_error_m, record.final_angular_error_deg = linear, angular
        self._publish_iteration()
        self.node.status.update(last_trial_success=success, last_trial_iterations=record.iterations)
        self.enter("DONE", "success" if success else reason)
        self._pending = self._waiting = self._next = None
        self.done.set()

    def _fail_unless(self, ok: bool, reason: str) -> None:
        if not ok:
            raise TrialFailed(reason)

    # -- SETUP --------------------------------------------------------------------------
    def _set_parameters(self, targets: tuple[str, ...] = (names.PERCEPTION_NODE, names.BELIEF_NODE,
                                                         names.PLANNER_NODE)) -> None:
        """Tell perception the (mis)calibrated camera, and every node the object."""
        self.enter("SETUP", "configuring perception, belief and planner")
        if not targets:
            self._setup_sim()
            return
        node, rest = targets[0], targets[1:]
        params = [Parameter("object", Parameter.Type.STRING, self.spec.object_name)]
        if node == names.PERCEPTION_NODE:
            camera = self.spec.camera_believed
            params += [Parameter("camera_xyz", Parameter.Type.DOUBLE_ARRAY, camera.position.tolist()),
                       Parameter("camera_quat_xyzw", Parameter.Type.DOUBLE_ARRAY, camera.quaternion.tolist())]
        request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])

        def done(response: SetParameters.Response) -> None:
            failed = [r.reason for r in response.results if not r.successful]
            self._fail_unless(not failed, f"setup: {node} refused parameters: {'; '.join(failed)}")
            self._set_parameters(rest)

        self.call(f"{node}/set_parameters", self.node.c_params[node], request, self.node.p_timeout_belief, done)

    def _setup_sim(self) -> None:
        self.enter("SETUP", "placing the object")
        # Paired trials place the object where the previous run left it: only a ground-truth
        # message newer than this one belongs to this set-up (and its stamp to its cloud).
        self._truth_before = self.node.latest(names.GROUND_TRUTH_OBJECT_POSE)
        pose = self.spec.object_pose(self.object_model.rest_z)
        request = SetupTrial.Request(object_name=self.spec.object_name, object_pose=cv.pose_to_ros(pose),
                                     depth_noise_std=self.spec.depth_noise_std, seed=self.spec.seed % (2**62),
                                     free_object=False)

        def done(response: SetupTrial.Response) -> None:
            self._fail_unless(response.success, f"setup: {response.message}")
            self.truth = cv.pose_from_ros(response.object_pose)
            self.record.true_pose = pose_list(self.truth)
            self.wait_for("ground truth of this set-up", self._truth_arrived,
                          time.monotonic() + self.node.p_timeout_connect, self._sense)

        self.call("sim/setup_trial", self.node.c_setup, request, self.node.p_timeout_setup, done)

    def _truth_arrived(self) -> bool:
        return self.truth is not None and truth_of_this_setup(
            self.node.latest(names.GROUND_TRUTH_OBJECT_POSE), self._truth_before, self.truth)

    # -- SENSE / INIT_BELIEF ------------------------------------------------------------
    def _sense(self) -> None:
        self.enter("SENSE", "fitting the object to the depth cloud")
        stamp = self.node.latest(names.GROUND_TRUTH_OBJECT_POSE).header.stamp
        self.state_stamp = stamp
        request = SamplePoses.Request(num_fits=self.node.p_num_fits, seed=self.spec.seed % (2**62) or 1,
                                      min_cloud_stamp=stamp)

        def done(response: SamplePoses.Response) -> None:
            self._fail_unless(response.success and len(response.poses.poses) > 0,
                              f"perception: {response.message or 'no pose samples'}")
            self._init_belief(response)

        self.call("perception/sample", self.node.c_sample, request, self.node.p_timeout_sense, done)

    def _init_belief(self, samples: SamplePoses.Response) -> None:
        self.enter("INIT_BELIEF", f"{len(samples.poses.poses)} pose samples")
        # The trial's own seed: paired strategies start from the same particles, and a trial's
        # belief does not depend on which trials the node served before.
        request = InitBelief.Request(samples=samples.poses, scores=list(samples.scores),
                                     seed=belief_seed(self.spec.seed))

        def done(response: InitBelief.Response) -> None:
            self._fail_unless(response.success, f"belief init: {response.message}")
            self.belief_stamp = response.belief_stamp
            self._begin_iteration()

        self.call("belief/initialize", self.node.c_init, request, self.node.p_timeout_belief, done)

    # -- one attempt --------------------------------------------------------------------
    def _publish_iteration(self) -> None:
        """The last attempt's record on the status topic (particles left out: too long for a status)."""
        if self.record.iteration_log:
            summary = {k: v for k, v in asdict(self.current).items() if k != "particles"}
            self.node.status.update(last_iteration=json.dumps(summary, default=_json_default))

    def _begin_iteration(self) -> None:
        self._publish_iteration()
        self.iteration += 1
        self.record.iteration_log.append(IterationRecord(iteration=self.iteration))
        self.enter("PLAN", "waiting for the belief")
        # The plan starts from /joint_states: take the one the sim published at the end of its
        # last job (lockstep: stamped with that job's end; a stale one made the sim reject an
        # approach 0.072 rad off, study trial 45).
        self.wait_for("belief estimate and a fresh joint state",
                      lambda: self._belief_current() and self._state_current(),
                      time.monotonic() + self.node.p_timeout_belief, self._plan)

    def _state_current(self) -> bool:
        return self.state_stamp is None or _stamp_at_least(self.node.latest(names.JOINT_STATES), self.state_stamp)

    @property
    def current(self) -> IterationRecord:
        return self.record.iteration_log[-1]

    def _belief_current(self) -> bool:
        return all(_stamp_at_least(self.node.latest(topic), self.belief_stamp)
                   for topic in (names.BELIEF_ESTIMATE, names.BELIEF_PARTICLES, names.BELIEF_HYPOTHESES))

    def _record_belief(self) -> None:
        assert self.truth is not None
        estimate = cv.pose_from_ros(self.node.latest(names.BELIEF_ESTIMATE).pose.pose)
        linear, dot_error, angular = pose_errors(estimate, self.truth, self.object_model.symmetry)
        it = self.current
        it.belief_linear_error_m, it.belief_angular_error_deg = linear, angular
        particles = [pose_list(p) for p in cv.pose_array_from_ros(self.node.latest(names.BELIEF_PARTICLES))]
        it.particles = subsample(particles, self.node.p_record_particles, self.rng)
        hypotheses = cv.pose_array_from_ros(self.node.latest(names.BELIEF_HYPOTHESES))
        it.p1 = pose_list(hypotheses[0]) if hypotheses else []
        if self.iteration == 1:
            self.record.initial_linear_error_m = linear
            self.record.initial_angular_error = dot_error
            self.record.initial_angular_error_deg = angular

    def _joint_state(self) -> JointState:
        state = self.node.latest(names.JOINT_STATES)
        self._fail_unless(state is not None, "no /joint_states from the sim")
        return state

    def _plan(self) -> None:
        self._record_belief()
        self.enter("PLAN", f"{self.config.plan_mode} plan")
        goal = PlanGrasp.Goal(strategy=self.config.plan_mode, start=self._joint_state(),
                              time_budget=self.node.p_plan_budget, belief_min_stamp=self.belief_stamp)

        def done(result: PlanGrasp.Result) -> None:
            it = self.current
            it.plan_time_s, it.plan_success, it.plan_message = result.plan_time, result.success, result.message
            costs = dict(zip(result.cost_names, result.cost_values))
            it.mean_jbar = float(costs.get("mean_jbar", math.nan))
            it.target_hypothesis = int(costs.get("target_hypothesis", 0))
            self._fail_unless(result.success, f"plan_failed: {result.message}")
            self.plan = result
            self._approach()

        self.send_goal("planner/plan_grasp", self.node.a_plan, goal, self.node.p_plan_budget + 60.0, done)

    def _approach(self) -> None:
        assert self.plan is not None
        self.enter("EXECUTE_APPROACH", f"{len(self.plan.approach.points)} waypoints, guarded")
        goal = ExecuteTrajectory.Goal(trajectory=self.plan.approach, guarded=True)

        def done(result: ExecuteTrajectory.Result) -> None:
            self.state_stamp = result.stop_state.header.stamp
            it = self.current
            outcome = _OUTCOMES.get(result.outcome, f"unknown({result.outcome})")
            it.approach_outcome = outcome
            it.approach_fraction = float(result.fraction_executed)
            it.approach_remaining_m = _palm_gap(result.stop_state, self.plan.approach)
            self.approach_path = result.executed_path
            if result.outcome == ExecuteTrajectory.Result.OUTCOME_COMPLETED:
                self._grasp()
                return
            self._fail_unless(result.outcome in (ExecuteTrajectory.Result.OUTCOME_CONTACT,
                                                 ExecuteTrajectory.Result.OUTCOME_TRACKING_ERROR),
                              f"approach {outcome}: {result.message}")
            it.contacts = [c.link_name for c in result.contacts.contacts]
            it.environment_contact = any(c.source == c.SOURCE_ENVIRONMENT for c in result.contacts.contacts)
            self._after_failure(result.contacts, result.stop_state, result.executed_path,
                                f"unexpected {outcome} on the approach ({', '.join(it.contacts) or 'arm'})")

        self.send_goal("execute approach", self.node.a_execute, goal, self.node.p_timeout_motion, done)

    def _grasp(self) -> None:
        assert self.plan is not None
        self.enter("GRASP", "closing the hand")
        target = _hand_target(self.plan.grasp, -1)
        goal = CloseHand.Goal(target=target)

        def done(result: CloseHand.Result) -> None:
            self.state_stamp = result.final_state.header.stamp
            it = self.current
            quality = result.quality
            it.grasp_closed = result.success
            it.epsilon, it.force_closure = float(quality.epsilon), bool(quality.force_closure)
            it.contacts = [c.link_name for c in result.contacts.contacts]
            record = self.record
            record.epsilon, record.epsilon_nominal = float(quality.epsilon), float(quality.epsilon_nominal)
            record.epsilon_min = self.config.epsilon_min(record.epsilon_nominal)
            self.enter("EVALUATE", f"force closure {quality.force_closure}, epsilon {quality.epsilon:.4f} "
                                   f"(min {record.epsilon_min:.4f})")
            if self.config.grasp_succeeded(quality.force_closure, quality.epsilon, quality.epsilon_nominal):
                self.finish(True, "")
                return
            self._after_failure(result.contacts, result.final_state, self.approach_path,
                                f"grasp without force closure at epsilon >= {record.epsilon_min:.4f}")

        self.send_goal("close hand", self.node.a_close, goal, self.node.p_timeout_motion, done)

    def _after_failure(self, contacts: Any, stop_state: JointState, path: Any, why: str) -> None:
        self.last_message = why
        if self.config.after_failure(self.iteration) is Next.GIVE_UP:
            reason = "single attempt failed" if self.config.strategy == "single" else "max_iterations"
            self.finish(False, f"{reason}: {why}")
            return
        self.enter("UPDATE_BELIEF", why)
        request = UpdateBelief.Request(contacts=contacts, stop_state=stop_state,
                                       executed_path=path if path is not None else UpdateBelief.Request().executed_path)

        def done(response: UpdateBelief.Response) -> None:
            it = self.current
            it.belief_updated, it.ess, it.update_message = response.updated, response.effective_sample_size, \
                response.message
            self._fail_unless(response.success, f"belief update: {response.message}")
            if response.updated:
                self.belief_stamp = response.belief_stamp
            self._retreat()

        self.call("belief/update", self.node.c_update, request, self.node.p_timeout_belief, done)

    # -- RETREAT ------------------------------------------------------------------------
    def _retreat(self) -> None:
        assert self.plan is not None
        self.enter("RETREAT", "opening the hand")
        goal = CloseHand.Goal(target=_hand_target(self.plan.grasp, 0), open=True)

        def opened(result: CloseHand.Result) -> None:
            self._fail_unless(result.success, f"open hand: {result.message}")
            self.state_stamp = result.final_state.header.stamp
            self.wait_for("the joint state after opening", self._state_current,
                          time.monotonic() + self.node.p_timeout_belief, self._plan_retreat)

        self.send_goal("open hand", self.node.a_close, goal, self.node.p_timeout_motion, opened)

    def _plan_retreat(self) -> None:
        self.enter("RETREAT", "lift and go home")
        request = PlanRetreat.Request(start=self._joint_state(), lift_height=self.node.p_lift)

        def planned(response: PlanRetreat.Response) -> None:
            if not response.success:
                self._reset_robot(f"retreat plan failed: {response.message}")
                return
            goal = ExecuteTrajectory.Goal(trajectory=response.trajectory, guarded=False)
            self.send_goal("execute retreat", self.node.a_execute, goal, self.node.p_timeout_motion, executed)

        def executed(result: ExecuteTrajectory.Result) -> None:
            self.state_stamp = result.stop_state.header.stamp
            if result.outcome != ExecuteTrajectory.Result.OUTCOME_COMPLETED:
                self._reset_robot(f"retreat {_OUTCOMES.get(result.outcome)}: {result.message}")
                return
            self.current.retreat = "planned"
            self._begin_iteration()

        self.call("planner/plan_retreat", self.node.c_retreat, request, self.node.p_timeout_belief, planned)

    def _reset_robot(self, why: str) -> None:
        """Fallback when the retreat cannot be planned or executed: the operator resets the robot
        (recorded, so a study can count how often it happened)."""
        self.node.get_logger().warning(f"{why}; resetting the robot home")
        self.current.retreat = f"reset ({why})"
        after = self.state_stamp  # the end of the sim's last job (the open or the retreat)

        def done(response: Trigger.Response) -> None:
            self._fail_unless(response.success, f"reset robot: {response.message}")
            # The reset's settle step publishes one joint state, stamped after that job's end.
            self.wait_for("the joint state after the reset",
                          lambda: _stamp_newer(self.node.latest(names.JOINT_STATES), after),
                          time.monotonic() + self.node.p_timeout_belief, self._after_reset)

        self.call("sim/reset_robot", self.node.c_reset_robot, Trigger.Request(), self.node.p_timeout_setup, done)

    def _after_reset(self) -> None:
        self.state_stamp = self.node.latest(names.JOINT_STATES).header.stamp
        self._begin_iteration()


_ROBOT = build_robot_model()
_HAND_JOINTS = frozenset(_ROBOT.hand_joint_names)
_KINEMATICS = Kinematics(_ROBOT)


def _palm_gap(stop_state: Any, approach: Any) -> float:
    """Palm distance [m] from where the approach stopped to its planned end (the pre-grasp);
    NaN when either configuration is unusable. Tells a contact on the final caging descent
    (a few cm) from one on the way there."""
    try:
        stop = cv.joint_positions_from_ros(stop_state, _ROBOT.joint_names)
        planned = cv.trajectory_from_ros(approach).reordered(_ROBOT.joint_names).positions[-1]
    except (InvalidInputError, IndexError):
        return math.nan
    palms = _KINEMATICS.link_poses(np.stack([stop, planned]), [PALM_LINK])[:, 0]
    return float(np.linalg.norm(palms[0, :3, 3] - palms[1, :3, 3]))


def _hand_target(trajectory: Any, index: int) -> JointState:
    """The hand joints of one point of a 21-joint trajectory, as a CloseHand target."""
    if not trajectory.points:
        raise TrialFailed("the planner returned an empty grasp trajectory")
    point = trajectory.points[index]
    pairs = [(name, value) for name, value in zip(trajectory.joint_names, point.positions) if name in _HAND_JOINTS]
    return JointState(name=[n for n, _ in pairs], position=[float(v) for _, v in pairs])


def truth_of_this_setup(msg: PoseStamped | None, before: PoseStamped | None, truth: Pose) -> bool:
    """``msg`` is the sim's ground truth published by the set-up whose reply said ``truth``:
    at the replied pose, and newer than ``before`` (the latest truth seen before the call)."""
    if msg is None or not np.allclose(cv.pose_from_ros(msg.pose).position, truth.position, atol=1e-6):
        return False
    if before is None:
        return True
    new, old = msg.header.stamp, before.header.stamp
    return (new.sec, new.nanosec) > (old.sec, old.nanosec)


def _stamp_at_least(msg: Any, stamp: Any) -> bool:
    if msg is None or stamp is None:
        return False
    have = msg.header.stamp
    return (have.sec, have.nanosec) >= (stamp.sec, stamp.nanosec)


def _stamp_newer(msg: Any, stamp: Any) -> bool:
    if msg is None:
        return False
    return stamp is None or (msg.header.stamp.sec, msg.header.stamp.nanosec) > (stamp.sec, stamp.nanosec)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def main(args: list[str] | None = None) -> None:
    run_node(OrchestratorNode, args, num_threads=4)


if __name__ == "__main__":
    main()
