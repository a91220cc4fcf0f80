"""``regrasp bench belief``: update time and posterior error reduction of the particle belief.

* ``update_ms_n{100,1000,5000}``: one full ``ParticleBelief.update`` (14 observed links,
  one contact, a 50-configuration swept path ending at the pre-grasp) from particles
  spread 2 cm / 0.05 rad around a pose 3 cm off the truth; median of repeats.
* ``update_ms_n1000_5links``: the same with only the 5 distal phalanges observed;
  ``update_ms_n1000_no_path``: without the swept path.
* ``posterior_error_reduction``: median over seeded simulator cases (mug, believed
  2-5 cm and a few degrees off, scripted guarded approach, torque contacts) of
  posterior / prior mean position error; ``posterior_improved_fraction`` the share of
  cases whose error shrank. Only cases whose approach stopped on a contact count (the
  orchestrator updates on an unexpected contact).
"""

from __future__ import annotations

import time

import numpy as np

from regrasp_belief.core.belief import BeliefConfig, ParticleBelief, pose_error
from regrasp_belief.core.likelihood import HandGeometry
from regrasp_common.core.contacts import SOURCE_OBJECT, SensedContact, TactileObservation
from regrasp_common.core.grasping import straight_approach
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import load_object
from regrasp_common.core.robot_model import build_robot_model
from regrasp_common.core.se3 import Pose

REQUIRED_KEYS: tuple[str, ...] = (
    "update_ms_n100", "update_ms_n1000", "update_ms_n5000", "update_ms_n1000_5links",
    "update_ms_n1000_no_path", "hypotheses_ms_n1000", "posterior_error_reduction",
    "posterior_improved_fraction",
)


def _median_ms(fn: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


def bench(*, quick: bool) -> tuple[dict[str, float], list[str]]:
    robot = build_robot_model()
    kin = Kinematics(robot)
    obj = load_object("mug")
    assert obj.grasp is not None
    geometry = HandGeometry.build(robot, kin)
    truth = Pose(np.array([0.6, 0.02, 0.0]), np.array([0.0, 0.0, np.sin(0.1), np.cos(0.1)]))
    rng = np.random.default_rng(0)
    waypoints = straight_approach(kin, robot.home, truth, obj.grasp, rng=rng)
    path = np.concatenate([np.linspace(a, b, 7, endpoint=False) for a, b in zip(waypoints[1:-1], waypoints[2:])]
                          + [waypoints[-1:]])
    path = path[np.linspace(0, len(path) - 1, 50).round().astype(int)]
    stop_q = path[-1]
    frame = kin.link_poses(stop_q, ["thumb_link_1"])[0, 0]
    contact = SensedContact("thumb_link_1", frame[:3, 3], frame[:3, 0], 1.0, 10.0, SOURCE_OBJECT)
    all_links = TactileObservation((contact,), geometry.links)
    distal = TactileObservation((contact,), ("index_link_2", "middle_link_2", "ring_link_2", "little_link_2",
                                             "thumb_link_1"))
    believed = Pose(truth.position + np.array([0.03, 0.0, 0.0]), truth.quaternion)
    repeats = 2 if quick else 7
    figures: dict[str, float] = {}

    def timed(n: int, observation: TactileObservation, swept: np.ndarray | None) -> float:
        belief = ParticleBelief(obj, geometry, config=BeliefConfig(num_particles=n), rng=np.random.default_rng(1))
        belief.initialize([believed])
        start = belief.particles

        def run() -> None:
            belief.particles = start
            belief.update(observation, stop_q, swept)
        return _median_ms(run, repeats)

    sizes = (100, 1000, 5000)
    for n in sizes:
        figures[f"update_ms_n{n}"] = timed(n, all_links, path)
    figures["update_ms_n1000_5links"] = timed(1000, distal, path)
    figures["update_ms_n1000_no_path"] = timed(1000, all_links, None)
    belief = ParticleBelief(obj, geometry, config=BeliefConfig(), rng=np.random.default_rng(2))
    belief.initialize([believed])
    figures["hypotheses_ms_n1000"] = _median_ms(belief.hypotheses, repeats)

    ratios = _error_ratios(robot, kin, obj, geometry, cases=2 if quick else 15)
    figures["posterior_error_reduction"] = float(np.median(ratios))
    figures["posterior_improved_fraction"] = float(np.mean(np.array(ratios) < 1.0))
    figures["error_cases"] = float(len(ratios))
    notes = [
        f"update: 14 observed links (1 contact) + a {len(path)}-configuration swept path; "
        f"medians of {repeats} runs; target N=1000 <= 50 ms",
        f"posterior_error_reduction: median posterior/prior mean position error over {len(ratios)} "
        "seeded sim cases that stopped on a contact (mug, belief 2-5 cm off)",
    ]
    return figures, notes


def _error_ratios(robot: object, kin: Kinematics, obj: object, geometry: HandGeometry, *, cases: int) -> list[float]:
    from regrasp_belief.scenario import guarded_scenario
    from regrasp_sim.core.world import HandSim

    sim = HandSim(robot, obj, rng=np.random.default_rng(3))  # type: ignore[arg-type]
    try:
        rng = np.random.default_rng(11)
        ratios: list[float] = []
        for attempt in range(4 * cases):
            scenario = guarded_scenario(sim, kin, rng)
            if not scenario.touched:
                continue
            belief = ParticleBelief(obj, geometry, config=BeliefConfig(),  # type: ignore[arg-type]
                                    rng=np.random.default_rng(attempt))
            belief.initialize(scenario.samples)
            prior, _ = pose_error(belief.estimate().mean, scenario.truth, obj)  # type: ignore[arg-type]
            belief.update(scenario.observation, scenario.stop_q, scenario.path_q)
            posterior, _ = pose_error(belief.estimate().mean, scenario.truth, obj)  # type: ignore[arg-type]
            ratios.append(posterior / prior)
            if len(ratios) == cases:
                break
        return ratios
    finally:
        sim.close()
