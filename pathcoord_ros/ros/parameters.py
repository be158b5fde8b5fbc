"""The node's parameters: declared from the one table, validated when set, read as a copy.

The parameter handler of the ``path_coordinator`` node (as Nav2's servers keep theirs):
every parameter of :data:`~pathcoord_ros.core.base.params.PARAM_SPECS` is declared with its
description, type and range; a run-time set of a wrong type or out of range is refused
saying why; a set is acted on only when the value changes (``ros2 param load`` and rqt
re-send every value); ``frame_id`` and ``obstacles_transient_local`` are read-only.
Planning reads :meth:`ParameterHandler.params`, an immutable copy taken once per plan.
"""

from __future__ import annotations

import traceback
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.base.errors import ParameterError
from ..core.base.params import PARAM_SPECS, SPECS, Params, ParamSpec
from .conversions import normalize_frame

_PTYPE = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}
_TYPE_WORD = {bool: "a bool", int: "an integer", float: "a double (write 1.0, not 1)", str: "a string"}

#: Parameters fixed at start-up (as Nav2 makes its frame and QoS parameters): the frame all
#: held data is in, and the durability of the obstacles subscription (re-creating it would
#: make every latched publisher replay its history in no fixed order).
READ_ONLY_PARAMS = frozenset({"frame_id", "obstacles_transient_local"})


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of a parameter: type, description, range, choices."""
    d = ParameterDescriptor(name=spec.name, type=_PTYPE[spec.type].value, description=spec.description,
                            read_only=spec.name in READ_ONLY_PARAMS)
    if spec.type is float and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                     step=0.0)]
    elif spec.type is int and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


class ParameterHandler:
    """Declares the node's parameters on ``node`` and keeps them valid (see the module
    docstring). Raises :class:`~pathcoord_ros.core.base.errors.ParameterError` when a value
    given at start-up (a params file, ``-p``) is invalid."""

    def __init__(self, node: Node) -> None:
        self.node = node
        for spec in PARAM_SPECS:
            try:
                node.declare_parameter(spec.name, spec.default, parameter_descriptor(spec))
            except InvalidParameterTypeException as e:
                raise ParameterError(f"parameter {spec.name!r} must be {_TYPE_WORD[spec.type]} "
                                     f"({e})") from None
            except InvalidParameterValueException as e:
                raise ParameterError(f"parameter {spec.name!r}: {e}") from None
        self.params()  # validates every start-up value with the shared table
        self._values: dict[str, Any] = {n: node.get_parameter(n).value for n in SPECS}
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._after_set)

    def value(self, name: str) -> Any:
        """The current value of one parameter (node-only ones included)."""
        return self.node.get_parameter(name).value

    def params(self) -> Params:
        """The planning parameters as they are now (a validated, immutable copy)."""
        return Params({s.name: self.value(s.name) for s in PARAM_SPECS if not s.node_only})

    @property
    def frame(self) -> str:
        """The node's frame, as tf2 compares frames (no leading slash)."""
        return normalize_frame(str(self.value("frame_id")))

    def mesh_options(self) -> dict[str, Any]:
        """The ``mesh.*`` parameters the marker conversion needs."""
        return {k: self.value(k) for k in ("mesh.decomposition", "mesh.cache_dir", "mesh.decomposition_budget")}

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a run-time set of a wrong type or out of range, saying why."""
        for p in parameters:
            spec = SPECS.get(p.name)
            if spec is None:
                continue  # a parameter rclpy itself declares (use_sim_time, ...)
            if p.type_ != _PTYPE[spec.type]:
                return SetParametersResult(successful=False,
                                           reason=f"parameter {p.name!r} must be {_TYPE_WORD[spec.type]}, "
                                                  f"got type {p.type_.name}")
            try:
                spec.validate(p.value)
            except ParameterError as e:
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _after_set(self, parameters: list[Parameter]) -> None:
        """Log a parameter only when its value changed (tools re-send every value)."""
        try:
            for p in parameters:
                if p.name not in SPECS or self._values.get(p.name) == p.value:
                    continue
                old, self._values[p.name] = self._values.get(p.name), p.value
                self.node.get_logger().info(f"parameter {p.name}: {old!r} -> {p.value!r} (counts from the next plan)")
        except Exception:  # noqa: BLE001 - the node must not die in a parameter callback
            self.node.get_logger().error(f"applying new parameters failed:\n{traceback.format_exc()}")
