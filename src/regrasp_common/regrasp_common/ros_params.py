"""Declaring ROS parameters with descriptions and ranges, in one call per parameter; the
shared observation model's parameters (``declare_observation_model``); and the one mechanism
for parameters that change while a node runs (``LiveParameters``).

Runtime tuning (``ros2 param set /planner alpha 2.0``): a node declares its tunable
parameters writable and everything else read-only *with the reason in the descriptor*
(``ros2 param describe`` shows it). ``LiveParameters`` checks each proposed change by
building the node's configuration from the current values with the change applied: a value
the configuration refuses is refused with that reason (``SetParametersResult(successful=False,
reason=...)``; range and type errors are refused by rclpy from the descriptor before that).
The node rebuilds its configuration from the current values at the start of every
plan/update (``LiveParameters.config()``), so a change takes effect at the next one and a
plan in progress keeps the values it started with.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from regrasp_common.core.errors import RegraspError
from regrasp_common.core.observation import ObservationModel, sensed_links
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.ros_status import StatusReporter


def declare(node: Node, name: str, default: Any, description: str, *,
            value_range: tuple[float, float] | None = None, read_only: bool = False, why: str = "") -> Any:
    """Declare ``name`` with a typed default, a description and an optional inclusive range;
    ``why``: the reason a read-only parameter is read-only (in the description and in the
    descriptor's ``additional_constraints``, which ``ros2 param describe`` prints).

    Returns the parameter's value (the default, or the override from a YAML/CLI).
    """
    if read_only and why:
        description = f"{description} [read-only: {why}]"
    descriptor = ParameterDescriptor(description=description, read_only=read_only,
                                     additional_constraints=f"read-only: {why}" if read_only and why else "")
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


OBSERVATION_PARAMETERS: dict[str, str] = {
    "obs_eta": "eta", "obs_lambda": "lam", "obs_d_max": "d_max", "obs_floor": "floor",
    "obs_normal_test": "normal_test", "obs_normal_tolerance": "normal_tolerance", "obs_links": "links",
    "obs_probes_per_link": "probes_per_link", "obs_probe_error": "probe_error",
    "obs_false_positive": "false_positive", "obs_false_negative": "false_negative"}
"""ROS parameter -> ``ObservationModel`` field."""

OBSERVATION_LIVE = frozenset({"obs_eta", "obs_lambda", "obs_d_max", "obs_floor", "obs_normal_test",
                              "obs_normal_tolerance", "obs_false_positive", "obs_false_negative"})
"""Observation-model parameters settable while the belief and planner run (the likelihood's
numbers); the others shape the probe geometry both nodes build at start-up."""

_OBSERVATION_WHY = "the link probes are built from it at start-up"
_OBSERVATION_BOTH = "; set it on /belief and /planner alike (the planner refuses to plan while their digests differ)"


def observation_model_from(values: Mapping[str, Any], base: ObservationModel) -> ObservationModel:
    """``base`` with the ``obs_*`` entries of ``values`` (raises InvalidInputError on a bad one)."""
    changes = {field: values[name] for name, field in OBSERVATION_PARAMETERS.items() if name in values}
    if "links" in changes:
        changes["links"] = tuple(changes["links"])
    return dataclasses.replace(base, **changes)


def declare_observation_model(node: Node, robot: RobotModel) -> ObservationModel:
    """Declare the shared observation model's ``obs_*`` parameters and build it.

    The belief and the planner both call this, so one YAML block (``/**`` in
    params/regrasp.yaml) configures the likelihood and the expected contacts alike. The
    likelihood's numbers (``OBSERVATION_LIVE``) are settable at run time, on both nodes; the
    probe geometry is read-only.
    """
    d = ObservationModel()

    def obs(name: str, default: Any, description: str, value_range: tuple[float, float] | None = None) -> Any:
        live = name in OBSERVATION_LIVE
        return declare(node, name, default, f"Observation model: {description}" + (_OBSERVATION_BOTH if live else ""),
                       value_range=value_range, read_only=not live, why="" if live else _OBSERVATION_WHY)

    values = {
        "obs_eta": obs("obs_eta", d.eta, "contact probability at the surface", (1e-3, 1.0)),
        "obs_lambda": obs("obs_lambda", d.lam, "decay with distance [1/m]", (0.0, 10_000.0)),
        "obs_d_max": obs("obs_d_max", d.d_max, "no contact beyond this distance [m]", (1e-3, 0.1)),
        "obs_floor": obs("obs_floor", d.floor, "probability floor of each reading", (0.0, 0.49)),
        "obs_normal_test": obs("obs_normal_test", d.normal_test,
                               "require the link's pad normal to oppose the surface normal "
                               "(off: unsigned torques also sense back/tip contacts)"),
        "obs_normal_tolerance": obs("obs_normal_tolerance", d.normal_tolerance,
                                    "with the normal test, opposing = dot(pad, surface) < this", (-1.0, 1.0)),
        "obs_links": obs("obs_links", list(sensed_links(robot)),
                         "observed links (phalanges, hand_palm, lbr_iiwa_link_7/6)"),
        "obs_probes_per_link": obs("obs_probes_per_link", d.probes_per_link, "probe points on each phalanx axis",
                                   (1, 20)),
        "obs_probe_error": obs("obs_probe_error", d.probe_error,
                               "outward error of the palm/arm-link probe spheres [m]", (1e-3, 0.05)),
        "obs_false_positive": obs("obs_false_positive", d.false_positive,
                                  "P(contact read | link not touching), per link and reading (the sim's "
                                  "contact_false_rate)", (0.0, 0.49)),
        "obs_false_negative": obs("obs_false_negative", d.false_negative,
                                  "P(no contact read | link touching), per link and reading (the sim's "
                                  "contact_missed_rate)", (0.0, 0.49)),
    }
    return observation_model_from(values, d)


C = TypeVar("C")


def config_from_values(base: C, values: Mapping[str, Any], *, prefix: str = "") -> C:
    """``base`` (a dataclass) with every field named ``prefix + field`` in ``values`` replaced
    (lists become tuples where the field holds a tuple); the dataclass validates."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(base):  # type: ignore[arg-type]
        name = prefix + f.name
        if name in values:
            value = values[name]
            changes[f.name] = tuple(value) if isinstance(getattr(base, f.name), tuple) else value
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]


class LiveParameters(Generic[C]):
    """Parameters settable while ``node`` runs: each change is validated by building the
    configuration with it, and ``config()`` rebuilds the configuration from the current values.

    ``build(values)`` maps every parameter's value ({name: value}) to the node's configuration
    and raises (InvalidInputError, ValueError or TypeError) on values it cannot use; the error's
    text is the refusal's reason. ``applied(config)`` (optional) runs after a change was accepted
    and set (e.g. to republish a digest). ``status`` (optional): a refusal is also published
    on the node's status topic (``StatusReporter.warn``: the one log line and the status), so a
    client that only watches the status sees why its ``ros2 param set`` did not take. Call
    after the node declared its parameters.
    """

    def __init__(self, node: Node, build: Callable[[Mapping[str, Any]], C], *,
                 applied: Callable[[C], None] | None = None, ignore: Iterable[str] = (),
                 status: StatusReporter | None = None) -> None:
        self._node = node
        self._status = status
        self._build = build
        self._ignore = frozenset(ignore)
        self._logger = node.get_logger()
        node.add_on_set_parameters_callback(self._validate)
        if applied is not None:
            node.add_post_set_parameters_callback(lambda _params: applied(self.config()))

    def values(self, proposed: Iterable[Parameter] = ()) -> dict[str, Any]:
        """Every parameter's current value, with ``proposed`` applied."""
        out = {name: p.value for name, p in self._node.get_parameters_by_prefix("").items()}
        out.update({p.name: p.value for p in proposed})
        return out

    def config(self) -> C:
        """The configuration from the current values (each plan/update starts with this)."""
        return self._build(self.values())

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        changed = [p for p in parameters if p.name not in self._ignore]
        if not changed:
            return SetParametersResult(successful=True)
        try:
            self._build(self.values(changed))
        except (RegraspError, ValueError, TypeError) as exc:
            listed = ", ".join(f"{p.name}={p.value!r}" for p in changed)
            reason = f"refused {listed}: {exc}"
            if self._status is not None:
                self._status.warn(reason)
            else:
                self._logger.warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        self._logger.info("set " + ", ".join(f"{p.name}={p.value!r}" for p in changed) + " (from the next plan/update)")
        return SetParametersResult(successful=True)
