"""Every dependency is declared, under a rosdep key that resolves on ROS 2 Jazzy.

What a user runs on a ROS machine is ``rosdep install --from-paths src --ignore-src``;
it fails on the first key rosdep does not know. The keys that resolve on Jazzy are the
top-level keys of rosdistro's ``rosdep/*.yaml`` and the package names of
``jazzy/distribution.yaml``: that list (one key a line, ``#`` comments) is read from
the file ``PMSM_ROSDEP_KEYS`` names (.ci/run names CI's copy). Without it the key check
is skipped with a reason (``PMSM_REQUIRE_ROSDEP_KEYS=1``, set by .ci/run, makes that a
failure).

The README's dependency table (between its ``dependencies:begin/end`` markers) is the
one statement of which import comes from which pip distribution under which key; this
test holds package.xml, requirements.in and the package's own imports to it.
"""
from __future__ import annotations

import ast
import os
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import REPO

KEYS_FILE = Path(os.environ['PMSM_ROSDEP_KEYS']) if os.environ.get('PMSM_ROSDEP_KEYS') else None
NO_KEY = '-'


def depends() -> dict[str, str]:
    """package.xml: key -> depend kind ('exec', 'test', ...)."""
    root = ET.parse(REPO / 'package.xml').getroot()
    out = {}
    for el in root:
        if el.tag.endswith('depend'):
            kind = el.tag[:-len('depend')].rstrip('_') or 'all'
            assert el.text.strip() not in out, f'{el.text} declared twice'
            out[el.text.strip()] = kind
    return out


def readme_table() -> list[dict[str, str]]:
    text = (REPO / 'README.md').read_text()
    m = re.search(r'<!-- dependencies:begin.*?-->\n(.*?)<!-- dependencies:end -->', text, re.S)
    assert m, 'README.md has no dependencies:begin/end table'
    lines = [ln for ln in m.group(1).strip().splitlines() if ln.startswith('|')]
    head = [c.strip() for c in lines[0].strip('|').split('|')]
    rows = []
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip().strip('|').split('|')]
        rows.append(dict(zip(head, cells)))
    return rows


def imports(folder: Path) -> set[str]:
    """Top-level modules imported by the .py files under ``folder`` (absolute imports)."""
    out = set()
    for path in folder.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split('.')[0])
    return out


def third_party(modules: set[str], own: set[str]) -> set[str]:
    return {m for m in modules if m not in sys.stdlib_module_names and m not in own
            and m != '__future__'}


def ros_packages(modules: set[str]) -> set[str]:
    """The modules that are ROS packages: their key is their own name. A ROS package is
    in the ament index, or (the pip ROS wheels here) comes from a ``ros-*`` distribution."""
    from importlib.metadata import packages_distributions

    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    dists = packages_distributions()
    out = set()
    for m in modules:
        if any(d.lower().startswith('ros-') for d in dists.get(m, ())):
            out.add(m)
            continue
        try:
            get_package_prefix(m)
        except (PackageNotFoundError, ValueError):
            continue
        out.add(m)
    return out


def test_package_xml_declares_every_import_as_the_readme_table_says():
    table = readme_table()
    deps = depends()
    by_import = {name.strip(): row for row in table for name in row['import'].split(',')}
    package = imports(REPO / 'pmsm_control')
    tests = imports(REPO / 'test')
    own = {'pmsm_control'} | {p.stem for p in (REPO / 'test').glob('*.py')}
    pkg_mods, test_mods = third_party(package, own), third_party(tests, own) - third_party(package, own)
    ros = ros_packages(pkg_mods | test_mods)
    # ROS packages are keys under their own names
    for m in sorted(ros & pkg_mods):
        assert deps.get(m) == 'exec', f'pmsm_control imports the ROS package {m}: ' \
                                      f'<exec_depend>{m}</exec_depend> is missing'
    # every other import has its row, and the row's key is in package.xml as that kind
    for mods, kind in ((pkg_mods - ros, 'exec'), (test_mods - ros, 'test')):
        for m in sorted(mods):
            assert m in by_import, f'{m} (imported by {kind} code) has no row in README\'s ' \
                                   'dependency table'
            row = by_import[m]
            if kind == 'exec':
                assert row['depend'] == 'exec', f'{m}: used by the package, table says {row}'
    for row in table:
        key = row['rosdep key']
        if key == NO_KEY:
            continue
        assert deps.get(key) == row['depend'], \
            f"package.xml must have <{row['depend']}_depend>{key}</...> (README table row {row})"
    # and nothing in package.xml that neither the table nor a ROS import explains
    explained = {row['rosdep key'] for row in table} | ros
    assert set(deps) <= explained, f'package.xml keys without a reason: {set(deps) - explained}'


def test_every_pip_distribution_is_in_requirements_in():
    """Also (above all) the ones without a key: the README's install line and the lock
    file are the only way they arrive."""
    wanted = {re.split(r'[\[<>=~! ]', ln.strip())[0].lower()
              for ln in (REPO / 'requirements.in').read_text().splitlines()
              if ln.strip() and not ln.startswith('#')}
    for row in readme_table():
        for dist in row['pip distribution'].split(','):
            if dist.strip() == NO_KEY:      # a ROS package that PyPI does not have (launch)
                continue
            assert dist.strip().lower() in wanted, f'{dist.strip()} missing from requirements.in'


def test_every_key_resolves_on_jazzy():
    if KEYS_FILE is None or not KEYS_FILE.is_file():
        where = f'not at {KEYS_FILE}' if KEYS_FILE else 'not given'
        reason = (f'the list of rosdep keys that resolve on Jazzy is {where} '
                  '(set PMSM_ROSDEP_KEYS to its path); the keys of package.xml were not '
                  'checked')
        if os.environ.get('PMSM_REQUIRE_ROSDEP_KEYS') == '1':
            pytest.fail(reason)
        pytest.skip(reason)
    keys = {ln.strip() for ln in KEYS_FILE.read_text().splitlines()
            if ln.strip() and not ln.startswith('#')}
    assert len(keys) > 1000, f'{KEYS_FILE}: only {len(keys)} keys, not a rosdistro key list'
    unknown = sorted(k for k in depends() if k not in keys)
    assert not unknown, f'package.xml keys that rosdep cannot resolve on Jazzy: {unknown}'
