"""Declaring ROS parameters with descriptions and ranges, in one call per parameter, and the
shared observation model's parameters (``declare_observation_model``)."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from regrasp_common.core.observation import ObservationModel, sensed_links
from regrasp_common.core.robot_model import RobotModel


def declare(node: Node, name: str, default: Any, description: str, *,
            value_range: tuple[float, float] | None = None, read_only: bool = False) -> Any:
    """Declare ``name`` with a typed default, a description and an optional inclusive range.

    Returns the parameter's value (the default, or the override from a YAML/CLI).
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if value_range is not None:
        low, high = value_range
        if isinstance(default, bool):
            raise TypeError("a bool parameter has no range")
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                                  step=0.0)]
    return node.declare_parameter(name, default, descriptor).value


def declare_observation_model(node: Node, robot: RobotModel) -> ObservationModel:
    """Declare the shared observation model's ``obs_*`` parameters (read-only) and build it.

    The belief and the planner both call this, so one YAML block (``/**`` in
    params/regrasp.yaml) configures the likelihood and the expected contacts alike.
    """
    d = ObservationModel()
    return ObservationModel(
        eta=declare(node, "obs_eta", d.eta, "Observation model: contact probability at the surface",
                    value_range=(1e-3, 1.0), read_only=True),
        lam=declare(node, "obs_lambda", d.lam, "Observation model: decay with distance [1/m]",
                    value_range=(0.0, 10_000.0), read_only=True),
        d_max=declare(node, "obs_d_max", d.d_max, "Observation model: no contact beyond this distance [m]",
                      value_range=(1e-3, 0.1), read_only=True),
        floor=declare(node, "obs_floor", d.floor, "Observation model: probability floor of each reading",
                      value_range=(0.0, 0.49), read_only=True),
        normal_test=declare(node, "obs_normal_test", d.normal_test,
                            "Observation model: require the link's pad normal to oppose the surface normal "
                            "(off: unsigned torques also sense back/tip contacts)", read_only=True),
        normal_tolerance=declare(node, "obs_normal_tolerance", d.normal_tolerance,
                                 "Observation model: with the normal test, opposing = dot(pad, surface) < this",
                                 value_range=(-1.0, 1.0), read_only=True),
        links=tuple(declare(node, "obs_links", list(sensed_links(robot)),
                            "Observation model: observed links (phalanges, hand_palm, lbr_iiwa_link_7/6)",
                            read_only=True)),
        probes_per_link=declare(node, "obs_probes_per_link", d.probes_per_link,
                                "Observation model: probe points on each phalanx axis", value_range=(1, 20),
                                read_only=True),
        probe_error=declare(node, "obs_probe_error", d.probe_error,
                            "Observation model: outward error of the palm/arm-link probe spheres [m]",
                            value_range=(1e-3, 0.05), read_only=True),
        false_positive=declare(node, "obs_false_positive", d.false_positive,
                               "Observation model: P(contact read | link not touching), per link and reading "
                               "(the sim's contact_false_rate)", value_range=(0.0, 0.49), read_only=True),
        false_negative=declare(node, "obs_false_negative", d.false_negative,
                               "Observation model: P(no contact read | link touching), per link and reading "
                               "(the sim's contact_missed_rate)", value_range=(0.0, 0.49), read_only=True),
    )
