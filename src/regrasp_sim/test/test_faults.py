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
from regrasp_sim.core.execution import ExecutionOptions, GuardConfig, Outcome, execute_trajectory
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


# -- spikes: transient false contacts ---------------------------------------------------

def _spikes(rate: float, trial_seed: int = 11, duration: float = 0.02) -> TouchFaults:
    return TouchFaults(TouchFaultConfig(spike_rate=rate, spike_duration=duration, seed=3), LINKS,
                       trial_seed=trial_seed)


def _spike_onsets(faults: TouchFaults, readings: int, length: float) -> list[tuple[tuple[str, float], ...]]:
    out = []
    for _ in range(readings):
        reading = faults.begin(0.0, length)
        assert reading.spikes is not None
        reading.spikes.draw_until(length)
        out.append(tuple((link, onset) for link, onset in reading.spikes.onsets if onset <= length))
    return out


def test_spike_and_fault_rates_out_of_range_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="spike_rate"):
        TouchFaultConfig(spike_rate=-0.1)
    with pytest.raises(InvalidInputError, match="spike_rate"):
        TouchFaultConfig(spike_rate=1000.0)  # more than one onset per bin
    with pytest.raises(InvalidInputError, match="spike_duration"):
        TouchFaultConfig(spike_duration=-0.01)
    with pytest.raises(InvalidInputError, match="spike_duration"):
        TouchFaultConfig(spike_duration=float("inf"))
    with pytest.raises(InvalidInputError, match="seed"):
        TouchFaultConfig(seed=-1)


def test_spike_draws_are_reproducible_per_seed_nested_across_rates_and_match_the_rate() -> None:
    readings, length = 200, 3.0
    low, high = _spike_onsets(_spikes(0.2), readings, length), _spike_onsets(_spikes(0.5), readings, length)
    assert all(set(a) <= set(b) for a, b in zip(low, high))  # the same uniforms, thresholded
    assert sum(map(len, low)) < sum(map(len, high))
    for rate, drawn in ((0.2, low), (0.5, high)):
        expected = rate * length * len(LINKS) * readings
        assert sum(map(len, drawn)) == pytest.approx(expected, rel=0.1)
    assert _spike_onsets(_spikes(0.2), readings, length) == low
    assert _spike_onsets(_spikes(0.2, trial_seed=12), readings, length) != low
    # Drawn step by step as a motion goes, or at once: the same spikes.
    faults = _spikes(0.5)
    stepped = []
    for _ in range(20):
        reading = faults.begin(0.0, length)
        assert reading.spikes is not None
        for t in np.arange(0.0, length, 1.0 / 240.0):
            reading.spikes.active(float(t))
        reading.spikes.draw_until(length)
        stepped.append(tuple((link, onset) for link, onset in reading.spikes.onsets if onset <= length))
    assert stepped == high[:20]


def test_spikes_leave_the_persistent_draws_as_they_were() -> None:
    plain = TouchFaults(TouchFaultConfig(false_rate=0.1, missed_rate=0.1, seed=3), LINKS, trial_seed=11)
    spiky = TouchFaults(TouchFaultConfig(false_rate=0.1, missed_rate=0.1, spike_rate=1.0, seed=3), LINKS,
                        trial_seed=11)
    for _ in range(50):
        a, b = plain.begin(0.0, 2.0), spiky.begin(0.0, 2.0)
        assert b.spikes is not None and a.spikes is None
        b.spikes.draw_until(2.0)
        assert (a.missed, a.false_onsets) == (b.missed, b.false_onsets)


def test_a_spike_reports_its_link_from_its_onset_for_its_duration_only() -> None:
    faults = TouchFaults(TouchFaultConfig(spike_rate=2.0, spike_duration=0.05, seed=1), LINKS[:1], trial_seed=2)
    reading = faults.begin(10.0, 5.0)
    assert reading.spikes is not None
    reading.spikes.draw_until(5.0)
    (link, onset), *_ = reading.spikes.onsets
    starts = [t for _, t in reading.spikes.onsets]
    quiet = next(t for t in np.arange(0.0, 5.0, 0.01)
                 if not any(s - 1e-9 <= t <= s + 0.05 + 1e-9 for s in starts))
    assert [c.link for c in faults.apply([], 10.0 + onset + 0.025, None, _contact)] == [link]
    assert faults.apply([], 10.0 + quiet, None, _contact) == []
    assert faults.counts.spikes == len(reading.spikes.onsets)


def _free_approach(world: HandSim, kinematics: Kinematics, rng: np.random.Generator) -> Trajectory:
    truth = _place(world, 0.6, 0.05, yaw=0.2)
    return _approach(world, kinematics, truth, rng)


def test_a_spike_stops_a_free_approach_unless_the_debounce_outlasts_it(
        world: HandSim, kinematics: Kinematics, rng: np.random.Generator) -> None:
    link = "middle_link_1"
    dt = world.config.time_step
    outcomes = {}
    for debounce in (GuardConfig().debounce_s, 0.05):
        trajectory = _free_approach(world, kinematics, np.random.default_rng(7))
        faults = TouchFaults(TouchFaultConfig(spike_rate=1.0, spike_duration=0.02, seed=5), (link,), trial_seed=9)
        world.faults = faults
        try:
            reading = faults.begin(world.time, trajectory.duration)
            result = execute_trajectory(world, trajectory, options=ExecutionOptions(
                debounce_steps=GuardConfig(debounce_s=debounce).debounce_steps(dt)))
        finally:
            world.faults = None
        assert reading.spikes is not None and reading.spikes.onsets  # spikes came during the motion
        outcomes[debounce] = (result, reading.spikes.onsets[0][1])
    stopped, first_onset = outcomes[GuardConfig().debounce_s]
    assert stopped.outcome == Outcome.CONTACT and [c.link for c in stopped.contacts] == [link]
    assert stopped.fraction_executed * trajectory.duration == pytest.approx(first_onset, abs=0.02)
    assert outcomes[0.05][0].outcome == Outcome.COMPLETED  # every 20 ms spike is shorter than the debounce


def test_the_debounce_counts_steps_over_threshold() -> None:
    dt = 1.0 / 240.0
    assert GuardConfig().debounce_steps(dt) == ExecutionOptions().debounce_steps == 2
    assert GuardConfig(debounce_s=0.0).debounce_steps(dt) == 1
    assert GuardConfig(debounce_s=dt).debounce_steps(dt) == 1
    assert GuardConfig(debounce_s=0.02).debounce_steps(dt) == 5
    with pytest.raises(InvalidInputError, match="guard_debounce_s"):
        GuardConfig(debounce_s=-0.001)
    for bound in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInputError, match="masked_torque_bound"):
            GuardConfig(masked_torque_bound=bound)


# -- masked links: a resumed approach after a suspected false contact ---------------------

def test_a_masked_false_contact_does_not_stop_the_approach_and_the_link_is_not_observed(
        world: HandSim, kinematics: Kinematics) -> None:
    link = "index_link_2"
    trajectory = _free_approach(world, kinematics, np.random.default_rng(8))
    world.faults = TouchFaults(TouchFaultConfig(false_rate=1.0), (link,), trial_seed=4)
    try:
        world.faults.begin(world.time, trajectory.duration)
        result = execute_trajectory(world, trajectory, options=ExecutionOptions(
            masked_links=frozenset({link}), masked_torque_bound=GuardConfig().masked_torque_bound))
    finally:
        world.faults = None
    assert result.outcome == Outcome.COMPLETED, result.message
    assert link not in result.observed_links and "index_link_1" in result.observed_links


def test_a_masked_link_that_keeps_pressing_still_stops(world: HandSim, kinematics: Kinematics) -> None:
    """Masking lifts a phalanx's threshold to the bound, nothing more: a real touch on it stops
    the arm at once, on the bound, on a proximal joint of its finger, or on the arm's torques."""
    truth = _place(world, 0.6, 0.05, yaw=0.2)
    # The believed mug 5 cm off: the thumb comes down on the rim.
    believed = Pose(truth.position - truth.rotation.apply([0.05, 0.0, 0.0]), truth.quaternion)
    trajectory = _approach(world, kinematics, believed, np.random.default_rng(12345))
    clean = execute_trajectory(world, trajectory)
    assert clean.outcome == Outcome.CONTACT and [c.link for c in clean.contacts] == ["thumb_link_1"], clean.message
    bound = GuardConfig().masked_torque_bound
    cases = {  # masked links, bound -> the link that stops the arm
        (frozenset({"thumb_link_1"}), bound): "thumb_link_1",  # its residual is over the bound at once
        (frozenset({"thumb_link_1"}), 2.0): "thumb_link_0",  # the thumb's proximal joint
        (frozenset({"thumb_link_0", "thumb_link_1"}), 5.0): "hand_palm",  # the palm/wrist guard (arm torques)
    }
    for (masked, limit), stopper in cases.items():
        _place(world, 0.6, 0.05, yaw=0.2)
        result = execute_trajectory(world, trajectory, options=ExecutionOptions(masked_links=masked,
                                                                                masked_torque_bound=limit))
        assert result.outcome == Outcome.CONTACT, (masked, limit, result.message)
        assert result.fraction_executed <= clean.fraction_executed + 0.01, (masked, limit)
        felt = {c.link: c.torque_residual for c in result.contacts}
        assert stopper in felt, (masked, limit, felt)
        if stopper in masked:
            assert felt[stopper] > limit
