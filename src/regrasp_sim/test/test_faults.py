"""Faulty touch: injected false and missed contacts, on the reported contacts only (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.grasping import straight_approach
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import Trajectory, time_parameterize
from regrasp_sim.core.contact_sensing import LinkContact
from regrasp_sim.core.execution import ExecutionOptions, Outcome, execute_trajectory
from regrasp_sim.core.faults import TouchFaultConfig, TouchFaults
from regrasp_sim.core.world import HandSim

LINKS = tuple(f"link_{i}" for i in range(20))


def _contact(link: str) -> LinkContact:
    return LinkContact(link, 0, 1.0)


def test_rates_out_of_range_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="false_rate"):
        TouchFaultConfig(false_rate=1.5)
    with pytest.raises(InvalidInputError, match="missed_rate"):
        TouchFaultConfig(missed_rate=float("nan"))


def test_draws_match_the_rates_and_lower_rates_are_a_subset_on_the_same_seed() -> None:
    readings = 2000
    low = TouchFaults(TouchFaultConfig(false_rate=0.05, missed_rate=0.05, seed=3), LINKS, trial_seed=11)
    high = TouchFaults(TouchFaultConfig(false_rate=0.10, missed_rate=0.10, seed=3), LINKS, trial_seed=11)
    false_low = false_high = missed_low = missed_high = 0
    for _ in range(readings):
        a, b = low.begin(0.0, 2.0), high.begin(0.0, 2.0)
        assert a.missed <= b.missed
        assert set(a.false_onsets) <= set(b.false_onsets)  # same links, same onsets
        assert all(0.0 <= onset <= 2.0 for _, onset in b.false_onsets)
        false_low, false_high = false_low + len(a.false_onsets), false_high + len(b.false_onsets)
        missed_low, missed_high = missed_low + len(a.missed), missed_high + len(b.missed)
    n = readings * len(LINKS)
    assert false_low / n == pytest.approx(0.05, abs=0.005) and missed_low / n == pytest.approx(0.05, abs=0.005)
    assert false_high / n == pytest.approx(0.10, abs=0.007) and missed_high / n == pytest.approx(0.10, abs=0.007)
    assert low.counts.readings == readings and low.counts.false_contacts == false_low
    # Another trial seed draws other faults; the same one the same.
    again = TouchFaults(TouchFaultConfig(false_rate=0.05, missed_rate=0.05, seed=3), LINKS, trial_seed=11)
    other = TouchFaults(TouchFaultConfig(false_rate=0.05, missed_rate=0.05, seed=3), LINKS, trial_seed=12)
    first = TouchFaults(TouchFaultConfig(false_rate=0.05, missed_rate=0.05, seed=3), LINKS, trial_seed=11)
    draws = [first.begin(0.0, 1.0) for _ in range(50)]
    assert [again.begin(0.0, 1.0) for _ in range(50)] == draws
    assert [other.begin(0.0, 1.0) for _ in range(50)] != draws


def test_apply_drops_missed_links_and_adds_false_ones_from_their_onset_on_watched_links() -> None:
    faults = TouchFaults(TouchFaultConfig(false_rate=1.0, missed_rate=1.0), LINKS[:3])
    reading = faults.begin(10.0, 1.0)
    assert reading.missed == frozenset(LINKS[:3])
    onsets = dict(reading.false_onsets)
    first = min(onsets, key=onsets.__getitem__)
    real = [_contact(LINKS[0]), _contact("unlisted")]
    before = faults.apply(real, 10.0 + onsets[first] - 1e-6, None, _contact)
    assert [c.link for c in before] == ["unlisted"]  # link_0 missed, no false contact due yet
    late = faults.apply(real, 11.0, None, _contact)
    # Every link is false from its onset on, except one the residuals flag (a real, missed contact).
    assert sorted(c.link for c in late) == sorted(["unlisted", LINKS[1], LINKS[2]])
    watched = faults.apply([], 11.0, frozenset({LINKS[2]}), _contact)
    assert [c.link for c in watched] == [LINKS[2]]
    faults.clear()
    assert faults.apply(real, 11.0, None, _contact) == real


def _place(sim: HandSim, x: float, y: float, yaw: float) -> Pose:
    sim.reset_robot(sim.robot.home)
    return sim.place_object(Pose(np.array([x, y, sim.object_model.rest_z]), Rotation.from_euler("z", yaw).as_quat()),
                            free=False)


def _approach(sim: HandSim, kin: Kinematics, believed: Pose, rng: np.random.Generator) -> Trajectory:
    assert sim.object_model.grasp is not None
    waypoints = straight_approach(kin, sim.joint_positions, believed, sim.object_model.grasp, rng=rng)
    return time_parameterize(waypoints, joint_names=sim.robot.joint_names,
                             velocity_limits=sim.robot.velocity_limits, speed_scale=0.4)


def test_a_false_contact_stops_a_free_approach_on_a_link_that_touches_nothing(
        world: HandSim, kinematics: Kinematics, rng: np.random.Generator) -> None:
    truth = _place(world, 0.6, 0.05, yaw=0.2)
    trajectory = _approach(world, kinematics, truth, rng)
    link = "index_link_2"
    faults = TouchFaults(TouchFaultConfig(false_rate=1.0), (link,), trial_seed=4)
    world.faults = faults
    try:
        reading = faults.begin(world.time, trajectory.duration)
        result = execute_trajectory(world, trajectory)
    finally:
        world.faults = None
    assert result.outcome == Outcome.CONTACT, result.message
    assert [c.link for c in result.contacts] == [link]
    assert link not in {c.robot_link for c in world.truth_contacts()}  # touching nothing
    onset = dict(reading.false_onsets)[link]
    assert result.fraction_executed == pytest.approx(onset / trajectory.duration, abs=0.02)
    assert np.all(np.isfinite(result.contacts[0].position))


def test_a_missed_contact_lets_the_guard_run_past_the_object_the_fingers_touch(
        world: HandSim, kinematics: Kinematics, rng: np.random.Generator) -> None:
    truth = _place(world, 0.6, 0.05, yaw=0.2)
    # The believed mug 5 cm off: the thumb comes down on the rim (test_world's guarded case).
    believed = Pose(truth.position - truth.rotation.apply([0.05, 0.0, 0.0]), truth.quaternion)
    trajectory = _approach(world, kinematics, believed, rng)
    clean = execute_trajectory(world, trajectory)
    assert clean.outcome == Outcome.CONTACT and clean.contacts, clean.message
    felt = {c.link for c in clean.contacts}
    _place(world, 0.6, 0.05, yaw=0.2)
    # Every thumb phalanx deaf for the reading: the thumb's contacts are never reported.
    deaf = tuple(link for link in world.sensed_links if link.startswith("thumb"))
    assert felt <= set(deaf)
    world.faults = TouchFaults(TouchFaultConfig(missed_rate=1.0), deaf)
    try:
        world.faults.begin(world.time, trajectory.duration)
        faulty = execute_trajectory(world, trajectory, options=ExecutionOptions())
    finally:
        world.faults = None
    assert not {c.link for c in faulty.contacts} & set(deaf)
    assert faulty.fraction_executed > clean.fraction_executed
