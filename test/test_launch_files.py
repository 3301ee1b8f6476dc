"""launch/*.launch.yaml, checked where ROS 2 launch is not installed.

Each file is read by pmsm_control.bringup.launch_file (the subset of the launch YAML
format it uses) and expanded with its defaults: every executable is an entry point of
setup.py (and installed), every parameter file it names exists and parses as a ROS 2
parameter file whose node keys match the node in any namespace, every parameter
(in the files and inline) is one the node declares, every argument declared is used
and every one used is declared, every include's arguments exist in the included file.
The files are installed (setup.py data_files). closed_loop --transport remote starts its
processes from sim.launch.yaml (test_closed_loop.py runs it).
"""
from __future__ import annotations

import fnmatch
import re
from pathlib import Path

import pytest
import yaml

from conftest import INSTALL_BASE
from pmsm_control.bringup import launch_file as L

REPO = Path(__file__).resolve().parents[1]
FILES = sorted((REPO / 'launch').glob('*.launch.yaml'))
ENTRY_POINTS = set(re.findall(r"'(\w+) = pmsm_control\.", (REPO / 'setup.py').read_text()))


def _declared_parameters() -> dict[str, set[str]]:
    from pmsm_control.control.speed_controller_params import parameter_specs as ctrl
    from pmsm_control.nodes.drive_bridge import parameter_specs as bridge
    from pmsm_control.nodes.motor_sim_params import parameter_specs as sim
    recorder = {'topics', 'output', 'max_bag_size', 'max_bag_duration', 'chunk_size',
                'chunk_interval', 'compression', 'qos_depth', 'discovery_period'}
    src = (REPO / 'pmsm_control' / 'nodes' / 'mcap_recorder.py').read_text()
    assert all(f"('{n}'," in src for n in recorder)      # the recorder's own declarations
    return {'motor_sim': {s.name for s in sim()}, 'drive_bridge': {s.name for s in bridge()},
            'speed_controller': {s.name for s in ctrl()}, 'mcap_recorder': recorder}


NODE_PARAMS = _declared_parameters()
#: executable -> the nodes it runs (drive_stack composes them)
NODES_OF = {'drive_stack': ('speed_controller', 'drive_bridge', 'motor_sim')}


def _flat(d: dict, prefix: str = '') -> list[str]:
    out = []
    for k, v in d.items():
        out += _flat(v, f'{prefix}{k}.') if isinstance(v, dict) else [prefix + k]
    return out


def test_every_launch_file_is_there_and_installed():
    names = {p.name for p in FILES}
    assert {'sim.launch.yaml', 'drive.launch.yaml', 'drive_stack.launch.yaml',
            'axes.launch.yaml'} <= names
    setup_py = (REPO / 'setup.py').read_text()
    assert "('share/' + PACKAGE + '/launch', glob('launch/*.launch.yaml'))" in setup_py
    share = INSTALL_BASE / 'pmsm_control' / 'share' / 'pmsm_control' / 'launch'
    assert {p.name for p in share.glob('*.launch.yaml')} == names, 'make build first'


@pytest.mark.parametrize('path', FILES, ids=lambda p: p.name)
def test_launch_file_executables_parameters_and_arguments(path):
    exp = L.expand(path, share=lambda pkg: REPO)
    assert exp.processes, path
    for proc in exp.processes:
        assert proc.pkg == 'pmsm_control'
        assert proc.exec in ENTRY_POINTS, f'{path.name}: {proc.exec} is no entry point'
        nodes = NODES_OF.get(proc.exec, (proc.exec,))
        fqns = [f'{proc.namespace}/{n}' for n in nodes]
        inline = [p for p in proc.params if not isinstance(p, Path)]
        files = [p for p in proc.params if isinstance(p, Path)]
        assert files, f'{path.name}: {proc.exec} takes no parameter file'
        for f in files:
            assert f.is_file(), f'{path.name}: {f} does not exist'
            doc = yaml.safe_load(f.read_text())
            assert isinstance(doc, dict) and doc, f
            matched = False
            for key, body in doc.items():
                assert set(body) == {'ros__parameters'}, (f, key)
                for node, fqn in zip(nodes, fqns):
                    # rcl's matching: '/**' any namespaces, a bare name the root only
                    pattern = key if key.startswith('/') else '/' + key
                    if fnmatch.fnmatchcase(fqn, pattern.replace('/**', '*')):
                        matched = True
                        unknown = set(_flat(body['ros__parameters'])) - NODE_PARAMS[node]
                        assert not unknown, f'{f.name}: {node} has no parameter(s) {unknown}'
            assert matched, f'{f.name}: no key matches {fqns}'
        for name, value in inline:
            assert any(name in NODE_PARAMS[n] for n in nodes), \
                f'{path.name}: {proc.exec} has no parameter {name}'
            yaml.safe_load(value)                       # what launch_ros parses it as
        if proc.lifecycle:
            assert proc.exec == 'drive_bridge' and proc.autostart
            assert ('autostart', 'false') in inline     # launch configures, not the node
    for f, declared in exp.declared.items():
        assert set(declared) == exp.used[f], \
            f'{f.name}: declared but unused {set(declared) - exp.used[f]}'


def test_axes_launch_has_two_namespaces_with_distinct_node_ids():
    exp = L.expand(REPO / 'launch' / 'axes.launch.yaml', share=lambda pkg: REPO)
    by_ns = {}
    for p in exp.processes:
        by_ns.setdefault(p.namespace, []).append(p)
    assert sorted(by_ns) == ['/axis0', '/axis1']
    ids = {}
    for ns, procs in by_ns.items():
        assert sorted(p.exec for p in procs) == ['drive_bridge', 'mcap_recorder', 'motor_sim',
                                                 'speed_controller']
        node_ids = {dict(q for q in p.params if not isinstance(q, Path)).get('node_id')
                    for p in procs if p.exec in ('motor_sim', 'drive_bridge')}
        ids[ns] = node_ids
        outputs = [dict(q for q in p.params if not isinstance(q, Path))['output']
                   for p in procs if p.exec == 'mcap_recorder']
        assert outputs == [f'runs/axes/{ns[1:]}']
    assert ids == {'/axis0': {'0'}, '/axis1': {'1'}}


def test_command_line_is_what_launch_ros_builds():
    exp = L.expand(REPO / 'launch' / 'sim.launch.yaml',
                   {'namespace': 'axis1', 'node_id': '1', 'channel': 'ws://127.0.0.1:9/',
                    'interface': 'remote', 'params_file': '/p.yaml'}, share=lambda pkg: REPO)
    sim = next(p for p in exp.processes if p.exec == 'motor_sim')
    assert sim.ros_args() == ['--ros-args', '-r', '__node:=motor_sim', '-r', '__ns:=/axis1',
                              '--params-file', '/p.yaml', '-p', 'interface:=remote',
                              '-p', 'channel:=ws://127.0.0.1:9/', '-p', 'node_id:=1']


@pytest.mark.parametrize('text, message', [
    ('launch:\n- arg: {name: a, default: x}\n- node: {pkg: pmsm_control, exec: motor_sim, '
     'param: [{name: channel, value: $(var b)}]}\n', r'\$\(var b\) is not a declared argument'),
    ('launch:\n- timer: {period: 1}\n', "action 'timer' is not supported"),
    ('nodes: []\n', 'one top-level key "launch"'),
    ('launch:\n- node: {pkg: pmsm_control, exec: motor_sim, respawn: true}\n',
     'respawn not supported'),
])
def test_what_the_reader_cannot_read_is_an_error(tmp_path, text, message):
    f = tmp_path / 'x.launch.yaml'
    f.write_text(text)
    with pytest.raises(L.LaunchFileError, match=message):
        L.expand(f, share=lambda pkg: REPO)
