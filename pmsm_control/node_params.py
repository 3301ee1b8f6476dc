"""The one parameter mechanism of every node: dataclass -> spec -> descriptor, and YAML.

A node's parameters are the fields of frozen dataclasses (``Sections``: ROS-name
prefix -> dataclass; several dataclasses may share the top level, prefix ``''``).
Each field gives:

- the ROS name: ``<prefix>.<field>``, or ``metadata['name']`` where the ROS name
  differs from the field's (``InverterSettings.Ts`` is ``control_period``);
- the default and type: the field's default (float -> double, int -> integer,
  bool, str -> string);
- the description, with its unit: the field's inline ``# comment``;
- the range: ``metadata['range'] = (from, to, step)`` (``param_range``); numbers
  without one are >= 0 (doubles) or >= 1 (integers); strings may list
  ``metadata['choices']``;
- read-only: the node's list of names a live change cannot make true.

``specs(...)`` lists ``ParamSpec``s (nodes/ros_params.py turns each into a
ParameterDescriptor), ``build(values, sections)`` turns a flat name -> value mapping
back into validated dataclasses (``ConfigError`` naming the key), ``render_yaml`` /
``render_markdown`` write config/<node>.yaml and the docs' parameter table from the
same specs, so every default is defined once, in its dataclass. No ROS import.
"""
from __future__ import annotations

import dataclasses
import inspect
import io
import math
import re
import tokenize
from typing import Any, Mapping, NamedTuple

from pmsm_control.config_errors import ConfigError, load_yaml_mapping

INF = math.inf

#: prefix -> dataclass, or prefix -> tuple of dataclasses sharing it
Sections = Mapping[str, Any]


def param_range(lo: float, hi: float, step: float = 0.0, **metadata) -> dict:
    """Field metadata of a ranged parameter: ``field(default=..., metadata=param_range(...))``."""
    return {'range': (lo, hi, step), **metadata}


class ParamSpec(NamedTuple):
    """One ROS parameter: what the node declares (ParameterDescriptor fields)."""

    name: str            # dotted ROS name, e.g. 'bntsmc.c1'
    default: Any         # float, int, bool or str (the dataclass default)
    type: str            # 'double', 'integer', 'bool' or 'string'
    description: str     # the field's inline comment (with unit)
    read_only: bool
    range: tuple | None  # (from, to, step) or None
    constraints: str     # human-readable; ParameterDescriptor.additional_constraints
    dynamic: bool = False  # a string that also takes a bool (ParameterDescriptor.dynamic_typing)


def field_comments(cls: type) -> dict[str, str]:
    """Inline ``# comment`` of each field line in the source of dataclass ``cls``."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, str] = {}
    line_name: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.NAME and tok.string in names and tok.start[0] not in line_name:
            line_text = tok.line.lstrip()
            if re.match(rf'{tok.string}\s*:', line_text):
                line_name[tok.start[0]] = tok.string
        elif tok.type == tokenize.COMMENT and tok.start[0] in line_name:
            out.setdefault(line_name[tok.start[0]], tok.string.lstrip('#').strip())
    return out


def _classes(sections: Sections):
    for prefix, classes in sections.items():
        for cls in (classes if isinstance(classes, tuple) else (classes,)):
            yield prefix, cls


def ros_name(prefix: str, f: dataclasses.Field) -> str:
    name = f.metadata.get('name', f.name)
    return f'{prefix}.{name}' if prefix else name


def _exponent_doc(field_name: str) -> str:
    """Description of an uncommented exponent field p<i>/q<i> (eqs. 8, 15)."""
    i = field_name[1:]
    part = 'numerator' if field_name[0] == 'p' else 'denominator'
    return (f'{part} of the exponent p{i}/q{i} of the terminal sliding surface '
            f'(dimensionless, odd, 1 < p{i}/q{i} < 2)')


def _spec(name: str, f: dataclasses.Field, default: Any, comment: str,
          read_only: bool) -> ParamSpec:
    if not comment and re.fullmatch(r'[pq]\d+', f.name):
        comment = _exponent_doc(f.name)
    rng = f.metadata.get('range')
    if isinstance(default, bool):
        kind, rng, constraints = 'bool', None, 'true or false'
    elif isinstance(default, int):
        kind = 'integer'
        if rng is None and re.fullmatch(r'[pq]\d*', f.name):
            # Exponent numerator/denominator of e^(p/q): odd (eqs. 8, 15); step 2 from 1
            # lets rclpy reject an even value before the law is even built.
            rng = (1, 99, 2)
        elif rng is None:
            rng = (1, 1000, 1)
        constraints = 'positive odd integer; 1 < p/q < 2' if rng[2] == 2 else \
            f'integer in [{rng[0]}, {rng[1]}]'
    elif isinstance(default, float):
        kind = 'double'
        if rng is None:  # gains and physical parameters are positive (validate() decides > vs >=)
            rng = (0.0, INF, 0.0)
        constraints = f'finite, in [{rng[0]:g}, {rng[1]:g}]'
    elif isinstance(default, str):
        kind, rng = 'string', None
        choices = f.metadata.get('choices')
        constraints = 'one of ' + ', '.join(choices) if choices else ''
        if f.metadata.get('bool'):       # true/false may also come as a YAML bool
            constraints += ' (or the bool true/false)'
    else:
        raise RuntimeError(f'{name}: unsupported parameter type {type(default).__name__}')
    return ParamSpec(name, default, kind, comment, read_only, rng, constraints,
                     bool(f.metadata.get('bool')))


def specs(sections: Sections, read_only: frozenset | set | tuple = (),
          descriptions: Mapping[str, str] | None = None,
          constraints: Mapping[str, str] | None = None) -> tuple[ParamSpec, ...]:
    """Every parameter of ``sections``, generated from the dataclasses' fields.

    ``read_only``: ROS names (or ``'<prefix>.*'``) a live change must not touch;
    ``descriptions``: for fields without an inline comment; ``constraints``: text
    replacing the generated one (e.g. the names a string may take).
    """
    out = []
    descriptions, constraints = descriptions or {}, constraints or {}
    for prefix, cls in _classes(sections):
        comments = field_comments(cls)
        defaults = cls()
        for f in dataclasses.fields(cls):
            name = ros_name(prefix, f)
            ro = name in read_only or f'{prefix}.*' in read_only
            spec = _spec(name, f, getattr(defaults, f.name),
                         comments.get(f.name) or descriptions.get(name, ''), ro)
            if name in constraints:
                spec = spec._replace(constraints=constraints[name])
            out.append(spec)
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise RuntimeError(f'parameter names defined twice: {sorted(n for n in names if names.count(n) > 1)}')
    return tuple(out)


def check_value(spec: ParamSpec, value: Any) -> Any:
    """``value`` of the spec's type and inside its range (what the descriptor enforces
    live, also for values read from a file); ConfigError naming the parameter."""
    if spec.type == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(spec.name, f'must be true or false, got {value!r}')
    elif spec.type == 'integer':
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(spec.name, f'must be an integer, got {value!r}')
    elif spec.type == 'double':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(spec.name, f'must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(spec.name, f'must be finite, got {value!r}')
    elif spec.dynamic and isinstance(value, bool):
        value = 'true' if value else 'false'
    elif not isinstance(value, str):
        raise ConfigError(spec.name, f'must be a string, got {value!r}')
    if spec.range is not None:
        lo, hi, step = spec.range
        if not lo <= value <= hi:
            raise ConfigError(spec.name, f'must be in [{lo:g}, {hi:g}], got {value!r}')
        if spec.type == 'integer' and step > 1 and (value - lo) % step:
            raise ConfigError(spec.name, f'must be {lo} + a multiple of {step}, got {value}')
    if spec.type == 'string' and spec.constraints.startswith('one of ') and \
            value not in spec.constraints[len('one of '):].split(' (')[0].split(', '):
        raise ConfigError(spec.name, f'must be {spec.constraints}, got {value!r}')
    return value


def build(values: Mapping[str, Any], sections: Sections,
          all_specs: tuple[ParamSpec, ...] | None = None) -> dict[str, Any]:
    """Validated dataclasses from a flat name -> value mapping (missing names keep
    their default): ``{prefix: obj}``, or ``{prefix: (obj, ...)}`` where several
    classes share a prefix. Each value is type- and range-checked against its spec,
    then each dataclass's own ``validate(prefix)`` runs. Unknown names are errors."""
    by_name = {s.name: s for s in (all_specs or specs(sections))}
    for name in values:
        if name not in by_name:
            raise ConfigError(name, 'unknown parameter')
    out: dict[str, Any] = {}
    for prefix, cls in _classes(sections):
        kwargs = {}
        for f in dataclasses.fields(cls):
            name = ros_name(prefix, f)
            if name in values:
                kwargs[f.name] = check_value(by_name[name], values[name])
        obj = cls(**kwargs)
        if hasattr(obj, 'validate'):
            obj.validate(f'{prefix}.' if prefix else '')
        if isinstance(sections[prefix], tuple):
            out[prefix] = out.get(prefix, ()) + (obj,)
        else:
            out[prefix] = obj
    return out


def defaults(all_specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Flat mapping name -> default."""
    return {s.name: s.default for s in all_specs}


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """ROS params-file nesting ({'bntsmc': {'c1': 1.0}}) to dotted names."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}.{key}' if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name))
        else:
            out[name] = value
    return out


def params_document(node_name: str, values: Mapping[str, Any], namespace: str = '') -> dict:
    """The ROS 2 params-file document of one node, the inverse of ``flatten``: dotted
    names become nested mappings under ``NODE: ros__parameters:``. In a namespace the
    key is the node's full name (``/axis0/motor_sim``): a bare name matches the node in
    the root namespace only."""
    nested: dict = {}
    for name, value in values.items():
        d = nested
        *path, last = name.split('.')
        for part in path:
            d = d.setdefault(part, {})
        d[last] = value
    return {f'{namespace}/{node_name}' if namespace else node_name: {'ros__parameters': nested}}


def load_params_file(path, node_name: str) -> dict[str, Any]:
    """Flat parameters of ``node_name`` from a ROS 2 params file (``ros__parameters``)."""
    data = load_yaml_mapping(path)
    try:
        params = data[node_name]['ros__parameters']
    except (KeyError, TypeError):
        raise ConfigError(str(path), f'no {node_name}: ros__parameters: mapping') from None
    return flatten(params)


def yaml_value(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        text = repr(v)
        return text if ('.' in text or 'e' in text or 'inf' in text) else text + '.0'
    if isinstance(v, str):
        return repr(v) if v == '' or ':' in v or v.strip() != v else v
    return str(v)


def render_yaml(node_name: str, all_specs: tuple[ParamSpec, ...], doc: str, module: str,
                values: Mapping[str, Any] | None = None, header: list[str] | None = None) -> str:
    """config/<node>.yaml: every parameter, nested by section, described. Without
    ``values`` every value is its default; ``header``: comment lines (without the ``#``)
    in place of the defaults' header."""
    values = values or {}
    if header is None:
        header = [f'Parameters of the {node_name} node ({doc}), SI units.',
                  'Every value equals its dataclass default (checked by a test);',
                  f'regenerate: python -m {module} yaml']
    lines = [f'# {h}'.rstrip() for h in header]
    lines += [f'# Use: ros2 run pmsm_control {node_name} --ros-args --params-file <this file>',
              f'{node_name}:', '  ros__parameters:']
    section = None
    for s in all_specs:
        prefix, _, key = s.name.rpartition('.')
        if prefix != section:
            section = prefix
            if prefix:
                lines.append(f'    {prefix}:')
        indent = '      ' if prefix else '    '
        ro = ' (read-only)' if s.read_only else ''
        lines.append(f'{indent}{key}: {yaml_value(values.get(s.name, s.default))}  '
                     f'# {s.description}{ro}')
    return '\n'.join(lines) + '\n'


def render_markdown(all_specs: tuple[ParamSpec, ...]) -> str:
    """The parameter table of docs/<node>.md (checked by a test)."""
    rows = ['| parameter | type | default | range / constraint | live | description |',
            '|---|---|---|---|---|---|']
    for s in all_specs:
        desc = s.description.replace('|', '\\|')
        rows.append(f'| `{s.name}` | {s.type} | `{yaml_value(s.default)}` | '
                    f'{s.constraints.replace("|", "/")} | {"no" if s.read_only else "yes"} '
                    f'| {desc} |')
    return '\n'.join(rows) + '\n'
