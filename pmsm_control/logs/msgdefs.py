"""Full ``ros2msg`` message definitions, built the way rosbag2's MCAP storage builds them.

rosbag2 (rosbag2_storage_mcap, message_definition_cache.cpp) stores for each type the
text of its ``.msg`` file followed, depth first and in sorted order, by every type it
depends on, each after a line of 80 ``=`` and ``MSG: pkg/Type``. Readers (Foxglove,
PlotJuggler, rosbags, mcap-ros2-support) decode the CDR payload from that text alone,
so the schema must be complete. The ``.msg`` files come from the ROS installation
itself (the ``share/<pkg>/msg`` directories the rosidl packages install), found
through the ament index or, where ``AMENT_PREFIX_PATH`` is not set (a pip install of
the ROS wheels), next to the Python prefix and the generated Python package.
No rclpy import: this is pure file look-up.
"""
from __future__ import annotations

import functools
import importlib.util
import os
import re
import sys
from pathlib import Path

DELIMITER = '=' * 80 + '\n'

# The same patterns as rosbag2's message_definition_cache.cpp, so that the text (and the
# order of the dependencies) is the one `ros2 bag record` writes.
_TYPENAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8',
                         'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_MAX_DEPTH = 50


class DefinitionNotFound(LookupError):
    """No .msg file for a type in any share directory searched."""


def _share_candidates(package: str) -> list[Path]:
    """Directories that may hold ``<package>``'s installed interface files."""
    found: list[Path] = []
    try:  # the ament index, as ros2 tools use it
        from ament_index_python.packages import get_package_share_directory
        found.append(Path(get_package_share_directory(package)))
    except Exception:  # noqa: BLE001 - not installed / AMENT_PREFIX_PATH unset: try others
        pass
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            found.append(Path(prefix) / 'share' / package)
    found.append(Path(sys.prefix) / 'share' / package)
    # The rosidl Python package of the interface lives in <prefix>/lib/pythonX.Y/site-packages
    # (or dist-packages); its .msg files in <prefix>/share/<package>.
    spec = importlib.util.find_spec(package) if _is_identifier(package) else None
    if spec is not None and spec.origin:
        origin = Path(spec.origin).resolve()
        for parent in origin.parents:
            if parent.name == 'lib':
                found.append(parent.parent / 'share' / package)
                break
    return found


def _is_identifier(name: str) -> bool:
    return name.isidentifier()


@functools.lru_cache(maxsize=None)
def definition_file(type_name: str) -> Path:
    """Path of the .msg file of ``pkg/msg/Type`` (or ``pkg/Type``)."""
    match = _TYPENAME.match(type_name)
    if not match:
        raise DefinitionNotFound(f'{type_name!r} is not a ROS type name (pkg/msg/Type)')
    package, namespace, name = match.group(1), (match.group(2) or 'msg/').rstrip('/'), \
        match.group(3)
    for share in _share_candidates(package):
        path = share / namespace / f'{name}.msg'
        if path.is_file():
            return path
    raise DefinitionNotFound(f'no {namespace}/{name}.msg for {type_name} in the share '
                             f'directory of package {package!r}')


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, as rosbag2 names them (sorted)."""
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def msg_definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of a type, e.g. ``std_msgs/msg/Float64``.

    Raises DefinitionNotFound if the type or one of its dependencies is not installed.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f'dependency depth over {_MAX_DEPTH} resolving {type_name}')
        text = definition_file(name).read_text()
        package = _TYPENAME.match(name).group(1)
        out = text
        for dep in dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + DELIMITER + f'MSG: {dep}\n' + append(dep, depth - 1)
        return out

    return append(type_name, _MAX_DEPTH)
