"""The package's launch files (launch/*.launch.yaml), read without ROS 2 launch.

``ros2 launch`` is what runs them on a ROS machine. This module reads the subset of
the launch YAML format they use, so that closed_loop can start its processes from
the same description and a test can check every file where launch is not installed:

- ``arg`` (name, default, description); ``node`` and ``lifecycle_node`` (pkg, exec,
  name, namespace, args, param: ``from`` a file or name/value, remap, autostart);
  ``group`` (scoped, children); ``include`` (file, arg);
- substitutions ``$(var NAME)`` and ``$(find-pkg-share PKG)``.

``expand(path, args)`` gives the processes the file starts, each as the executable
and the command line launch_ros would build (``--ros-args -r __node:= -r __ns:=
--params-file FILE -p NAME:=VALUE ...``, parameters in the file's order: a later one
wins). Anything outside the subset is an error, not silently skipped. No ROS import.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml

PACKAGE = 'pmsm_control'
_SUBST = re.compile(r'\$\(\s*([a-z-]+)\s+([^)\s]+)\s*\)')
NODE_KINDS = ('node', 'lifecycle_node')


class LaunchFileError(ValueError):
    """A launch file this module cannot read, or one that is wrong; names the file."""


@dataclass
class Process:
    """One process of a launch description."""

    pkg: str
    exec: str
    name: str | None
    namespace: str
    args: list[str] = field(default_factory=list)
    params: list = field(default_factory=list)   # Path (a file) or (name, value) in order
    remaps: list[tuple[str, str]] = field(default_factory=list)
    lifecycle: bool = False
    autostart: bool = False
    source: Path | None = None                     # the file that declares it

    def ros_args(self) -> list[str]:
        """The command line after the executable, as launch_ros builds it."""
        out = [*self.args, '--ros-args']
        if self.name:
            out += ['-r', f'__node:={self.name}']
        if self.namespace:
            out += ['-r', f'__ns:={self.namespace}']
        for p in self.params:
            if isinstance(p, Path):
                out += ['--params-file', str(p)]
            else:
                out += ['-p', f'{p[0]}:={p[1]}']
        for a, b in self.remaps:
            out += ['-r', f'{a}:={b}']
        return out


@dataclass
class Expansion:
    """What a launch file (and what it includes) declares and uses."""

    processes: list[Process] = field(default_factory=list)
    declared: dict[Path, dict[str, str | None]] = field(default_factory=dict)
    used: dict[Path, set[str]] = field(default_factory=dict)
    includes: list[Path] = field(default_factory=list)


def package_share() -> Path:
    """share/pmsm_control of the installed package, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE))
    except Exception:  # noqa: BLE001 - not sourced: the source tree
        return Path(__file__).resolve().parents[2]


def launch_path(name: str) -> Path:
    """launch/NAME of the installed package (or the source tree)."""
    return package_share() / 'launch' / name


def _load(path: Path) -> list:
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise LaunchFileError(f'{path}: no such launch file') from None
    except yaml.YAMLError as exc:
        raise LaunchFileError(f'{path}: not YAML ({exc})') from None
    if not isinstance(doc, dict) or list(doc) != ['launch'] or not isinstance(doc['launch'], list):
        raise LaunchFileError(f'{path}: expected one top-level key "launch" with a list')
    return doc['launch']


def expand(path: str | Path, args: dict[str, str] | None = None,
           share: Callable[[str], Path] | None = None) -> Expansion:
    """The processes of launch file ``path`` with launch arguments ``args``."""
    share = share or (lambda pkg: package_share() if pkg == PACKAGE else _unknown_pkg(pkg))
    out = Expansion()
    _file(Path(path), dict(args or {}), share, out)
    return out


def _unknown_pkg(pkg: str) -> Path:
    raise LaunchFileError(f'$(find-pkg-share {pkg}): only {PACKAGE} is known here')


def _file(path: Path, given: dict, share, out: Expansion) -> None:
    actions = _load(path)
    declared = out.declared.setdefault(path, {})
    used = out.used.setdefault(path, set())
    ctx: dict[str, str] = {}

    def subst(value) -> str:
        if isinstance(value, bool):
            return 'true' if value else 'false'
        if not isinstance(value, (str, int, float)):
            raise LaunchFileError(f'{path}: expected a string, got {value!r}')

        def one(m):
            kind, arg = m.group(1), m.group(2)
            if kind == 'var':
                used.add(arg)
                if arg not in ctx:
                    raise LaunchFileError(f'{path}: $(var {arg}) is not a declared argument')
                return ctx[arg]
            if kind == 'find-pkg-share':
                return str(share(arg))
            raise LaunchFileError(f'{path}: substitution $({kind} ...) is not supported here')
        return _SUBST.sub(one, str(value))

    def walk(items, scope: dict) -> None:
        nonlocal ctx
        for item in items:
            if not isinstance(item, dict) or len(item) != 1:
                raise LaunchFileError(f'{path}: each action is a one-key mapping, got {item!r}')
            (kind, body), = item.items()
            if kind == 'arg':
                name = body['name']
                default = body.get('default')
                declared[name] = None if default is None else str(default)
                if name in given:
                    ctx[name] = str(given[name])
                elif default is not None:
                    ctx[name] = subst(default)
                else:
                    raise LaunchFileError(f'{path}: argument {name} has no default and '
                                          'was not given')
            elif kind in NODE_KINDS:
                out.processes.append(_process(body, kind, subst, path))
            elif kind == 'group':
                saved = dict(ctx)
                walk(body.get('children', []), scope)
                if body.get('scoped', True) not in (False, 'false', 'False'):
                    ctx = saved
            elif kind == 'include':
                inc = Path(subst(body['file']))
                out.includes.append(inc)
                inc_args = {a['name']: subst(a['value']) for a in body.get('arg', [])}
                _file(inc, inc_args, share, out)
                unknown = set(inc_args) - set(out.declared.get(inc, {}))
                if unknown:
                    raise LaunchFileError(f'{path}: include {inc.name} has no argument(s) '
                                          f'{", ".join(sorted(unknown))}')
            else:
                raise LaunchFileError(f'{path}: action {kind!r} is not supported here')
    walk(actions, ctx)
    unknown = set(given) - set(declared)
    if unknown and not out.includes:
        raise LaunchFileError(f'{path}: no argument(s) {", ".join(sorted(unknown))}')


def _process(body: dict, kind: str, subst, path: Path) -> Process:
    known = {'pkg', 'exec', 'name', 'namespace', 'args', 'param', 'remap', 'output',
             'autostart'}
    extra = set(body) - known
    if extra:
        raise LaunchFileError(f'{path}: {kind} {body.get("exec")}: attribute(s) '
                              f'{", ".join(sorted(extra))} not supported here')
    params = []
    for p in body.get('param', []):
        if 'from' in p:
            params.append(Path(subst(p['from'])))
        else:
            params.append((p['name'], subst(p['value'])))
    ns = subst(body.get('namespace', ''))
    if ns and not ns.startswith('/'):
        ns = '/' + ns
    autostart = subst(body.get('autostart', 'false')).lower() == 'true'
    return Process(pkg=subst(body['pkg']), exec=subst(body['exec']),
                   name=subst(body['name']) if 'name' in body else None, namespace=ns,
                   args=subst(body.get('args', '')).split(), params=params,
                   remaps=[(subst(r['from']), subst(r['to'])) for r in body.get('remap', [])],
                   lifecycle=kind == 'lifecycle_node', autostart=autostart, source=path)
