"""LiveParameters on a bare rclpy node: a change is validated by building the config with it
(refused with the config's reason), applies from the next ``config()``, and read-only
parameters say why in their descriptor."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.ros_params import LiveParameters, config_from_values, declare


@dataclasses.dataclass(frozen=True, kw_only=True)
class Window:
    low: float = 0.0
    high: float = 1.0
    widths: tuple[float, ...] = (1.0, 2.0)

    def __post_init__(self) -> None:
        if not self.low < self.high:
            raise InvalidInputError(f"window: need low < high, got {self.low} >= {self.high}")


@pytest.fixture()
def node() -> Iterator[Any]:
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("live_parameters_test", context=context)
    yield node
    node.destroy_node()
    context.try_shutdown()


def test_a_change_is_validated_by_the_config_and_applies_from_the_next_config(node: Any) -> None:
    declare(node, "low", 0.0, "lower bound", value_range=(-10.0, 10.0))
    declare(node, "high", 1.0, "upper bound", value_range=(-10.0, 10.0))
    declare(node, "widths", [1.0, 2.0], "widths")
    declare(node, "size", 3, "fixed", read_only=True, why="sized once at start-up")
    applied: list[Window] = []

    def build(values: Mapping[str, Any]) -> Window:
        return config_from_values(Window(), values)

    live = LiveParameters(node, build, applied=applied.append)
    assert live.config() == Window()
    [ok] = node.set_parameters([Parameter("high", value=5.0)])
    assert ok.successful and live.config().high == 5.0 and applied[-1].high == 5.0
    [refused] = node.set_parameters([Parameter("low", value=6.0)])
    assert not refused.successful and "low=6.0" in refused.reason and "need low < high" in refused.reason
    assert live.config() == Window(high=5.0)
    # Atomic: low and high together pass where either alone would not.
    assert node.set_parameters_atomically([Parameter("low", value=7.0), Parameter("high", value=8.0)]).successful
    assert live.config() == Window(low=7.0, high=8.0)
    assert node.set_parameters([Parameter("widths", value=[3.0])])[0].successful
    assert live.config().widths == (3.0,)
    [read_only] = node.set_parameters([Parameter("size", value=4)])
    assert not read_only.successful and "read-only" in read_only.reason
    descriptor = node.describe_parameter("size")
    assert descriptor.read_only and descriptor.additional_constraints == "read-only: sized once at start-up"
    assert "sized once at start-up" in descriptor.description


def test_a_refused_change_is_published_on_the_status_topic_too(node: Any) -> None:
    from regrasp_common.ros_status import StatusReporter

    declare(node, "low", 0.0, "lower bound", value_range=(-10.0, 10.0))
    declare(node, "high", 1.0, "upper bound", value_range=(-10.0, 10.0))
    declare(node, "widths", [1.0, 2.0], "widths")
    published: list[tuple[str, str]] = []

    class Recording(StatusReporter):
        def publish(self, level: str, message: str, **values: object) -> None:
            published.append((level, message))
            super().publish(level, message, **values)

    live = LiveParameters(node, lambda values: config_from_values(Window(), values), status=Recording(node))
    [refused] = node.set_parameters([Parameter("low", value=6.0)])
    assert not refused.successful and published == [("warn", refused.reason)]
    assert "need low < high" in published[0][1] and live.config() == Window()
    assert node.set_parameters([Parameter("high", value=5.0)])[0].successful and len(published) == 1
