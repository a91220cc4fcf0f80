"""``regrasp bench grasp``: the capture region of the object's grasp spec (one straight attempt).

Figures: success rate of a single straight approach + close per band of belief position
error (0-1, 1-2, 2-3, 3-4, 4-5, 5-7 cm; yaw error σ 0.2 rad), the outcome counts, and
``grasp_tolerance_m``: the upper edge of the last band, counted from 0, in which at least
half the attempts succeed. ``REGRASP_BENCH_OBJECT`` picks the object (default mug), so a
user can judge the grasp spec of their own mesh before running a study.
"""

from __future__ import annotations

import os

import numpy as np

from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import load_object
from regrasp_common.core.robot_model import build_robot_model
from regrasp_common.core.se3 import Pose
from regrasp_sim.core.tolerance import AttemptOutcome, random_offsets, single_attempts, success_by_error
from regrasp_sim.core.world import HandSim

REQUIRED_KEYS: tuple[str, ...] = ("grasp_nominal_epsilon", "grasp_attempts")
EDGES = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.07)


def bench(*, quick: bool) -> tuple[dict[str, float], list[str]]:
    name = os.environ.get("REGRASP_BENCH_OBJECT", "mug")
    robot = build_robot_model()
    obj = load_object(name)
    sim = HandSim(robot, obj, rng=np.random.default_rng(0))
    try:
        count = 6 if quick else 120
        truth = Pose.from_xyz_rpy((0.6, 0.0, obj.rest_z), (0.0, 0.0, 0.6))
        offsets = random_offsets(count, EDGES[-1], 0.2, np.random.default_rng(2013))
        nominal, attempts = single_attempts(sim, Kinematics(robot), truth, offsets)
    finally:
        sim.close()
    figures: dict[str, float] = {"grasp_nominal_epsilon": nominal, "grasp_attempts": float(len(attempts))}
    for outcome in AttemptOutcome:
        figures[f"grasp_{outcome.value}"] = float(sum(a.outcome is outcome for a in attempts))
    tolerance = 0.0
    for low, high, wins, tried in success_by_error(attempts, EDGES):
        key = f"grasp_success_{low * 100:.0f}_{high * 100:.0f}cm"
        figures[key] = wins / tried if tried else float("nan")
        if tolerance == low and tried and wins / tried >= 0.5:
            tolerance = high
    figures["grasp_tolerance_m"] = tolerance
    notes = [f"object {name!r}: one straight top approach per believed pose, guarded, then close; success = "
             "force closure with epsilon >= 0.5 nominal (the orchestrator's test)",
             "grasp_tolerance_m: upper edge of the last error band, from 0, with >= 50 % success"]
    return figures, notes
