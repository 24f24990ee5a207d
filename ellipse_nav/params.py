"""Parameter declaration from a spec table, validation, frozen-gains rebuild.

Every node declares its parameters from a tuple of :class:`ParamSpec`, each
with a description, a unit and a range, so ``ros2 param describe`` tells a
user what a number means and which values are allowed. A change goes through
two steps:

1. the on-set callback builds the node's frozen settings object from the
   current values overlaid with the requested ones; if the range check or
   the builder (a frozen dataclass's ``__post_init__``) raises ``ValueError``,
   the change is refused with that reason and nothing changes;
2. the post-set callback hands the new object to the node, which uses it
   from its next step on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default, meaning, unit and allowed range.

    Attributes
    ----------
    name : str
    default : bool, int, float, str or list
        The value in config/<node>.yaml (a test checks they agree).
    description : str
    unit : str
        SI unit shown in the description, e.g. ``m/s``; empty if none.
    low, high : float or int, optional
        Inclusive range for numeric parameters.
    read_only : bool
        Ports, rates and hardware facts: set only at start-up.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | int | None = None
    high: float | int | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        """Return the ParameterDescriptor (description, range, read_only)."""
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        desc = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                desc.integer_range = [IntegerRange(
                    from_value=int(self.low), to_value=int(self.high), step=1)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return desc

    def check(self, value: Any) -> str | None:
        """Return why ``value`` is not allowed, or None if it is."""
        if isinstance(self.default, float) and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                return f'{self.name} must be finite, got {value}'
        if self.low is not None and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            if value < self.low or value > self.high:
                return f'{self.name}={value} is outside [{self.low}, {self.high}]'
        return None


def declare(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return the current values by name.

    Values given at start-up (``--params-file``, ``-p``) override the
    defaults; an out-of-range start-up value makes rclpy raise, so a node
    never starts with a value its own callback would refuse.
    """
    node.declare_parameters('', [(s.name, s.default, s.descriptor()) for s in specs])
    return values(node, specs)


def values(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Return the current values of ``specs`` on ``node`` by name."""
    return {s.name: node.get_parameter(s.name).value for s in specs}


class LiveSettings:
    """Keeps a node's frozen settings object in step with its parameters.

    Parameters
    ----------
    node : rclpy.node.Node
    specs : sequence of ParamSpec
    build : callable
        ``build(values: dict) -> settings``; raises ``ValueError`` with a
        reason if the combination is invalid (e.g. ``l1 > target_radius``).
    on_change : callable, optional
        Called with the new settings after a successful change.

    Attributes
    ----------
    current : object
        The settings the node must use on its next step.
    """

    def __init__(self, node: Node, specs: Sequence[ParamSpec],
                 build: Callable[[dict[str, Any]], Any],
                 on_change: Callable[[Any], None] | None = None) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._build = build
        self._on_change = on_change
        self.current = build(declare(node, specs))
        self._pending: Any = None
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        candidate = values(self._node, self._specs.values())
        for param in params:
            spec = self._specs.get(param.name)
            if spec is None:
                continue
            reason = spec.check(param.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
            candidate[param.name] = param.value
        try:
            self._pending = self._build(candidate)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _commit(self, params: list[Parameter]) -> None:
        if self._pending is None or not any(p.name in self._specs for p in params):
            return
        self.current, self._pending = self._pending, None
        if self._on_change is not None:
            self._on_change(self.current)
