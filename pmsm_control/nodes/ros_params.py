"""ROS side of the one parameter mechanism: generated specs -> declared parameters.

Every node's parameters are fields of dataclasses; node_params.py turns
them into ``ParamSpec``s (name, default, type, description with the unit, range,
read-only) and back into validated dataclasses. This module is the one place that
turns a spec into an rclpy ``ParameterDescriptor`` and declares it.
"""
from __future__ import annotations

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

from pmsm_control.node_params import ParamSpec


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor of one generated parameter spec."""
    d = ParameterDescriptor(name=spec.name, description=spec.description,
                            additional_constraints=spec.constraints, read_only=spec.read_only)
    if spec.type == 'double':
        d.type = ParameterType.PARAMETER_DOUBLE
        lo, hi, step = spec.range
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=float(step))]
    elif spec.type == 'integer':
        d.type = ParameterType.PARAMETER_INTEGER
        lo, hi, step = spec.range
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step))]
    elif spec.type == 'bool':
        d.type = ParameterType.PARAMETER_BOOL
    else:
        d.type = ParameterType.PARAMETER_STRING
    # a string that also takes a bool (delay_compensation: auto, or true/false as before)
    d.dynamic_typing = spec.dynamic
    return d


def declare(node, specs) -> dict:
    """Declare every spec on ``node``; returns name -> value (defaults or overrides)."""
    node.declare_parameters('', [(s.name, s.default, descriptor(s)) for s in specs])
    return {s.name: node.get_parameter(s.name).value for s in specs}
