"""The Foxglove layout (foxglove/pmsm_control.json): installed, complete, and every
plotted path a field of a topic the nodes publish."""
import importlib
import json
import re
from pathlib import Path

from conftest import INSTALL_BASE

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO / 'foxglove' / 'pmsm_control.json'
#: what the nodes publish (README "Topics"), as the layout may use it
PUBLISHED = {'/speed_ref': 'std_msgs/msg/Float64', '/speed': 'std_msgs/msg/Float64',
             '/iq': 'std_msgs/msg/Float64', '/id': 'std_msgs/msg/Float64',
             '/d1_hat': 'std_msgs/msg/Float64', '/joint_states': 'sensor_msgs/msg/JointState'}


def get_message(type_name):
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _panels(node):
    if isinstance(node, str):
        return [node]
    return _panels(node['first']) + _panels(node['second'])


def test_the_layout_is_installed_and_plots_speed_setpoint_d1_hat_and_iq():
    installed = INSTALL_BASE / 'pmsm_control' / 'share' / 'pmsm_control' / 'foxglove' / 'pmsm_control.json'
    assert installed.read_text() == SOURCE.read_text()
    doc = json.loads(SOURCE.read_text())
    panels = _panels(doc['layout'])
    assert sorted(panels) == sorted(doc['configById'])           # every panel placed once
    enabled = set()
    for pid in panels:
        assert pid.startswith('Plot!')
        for path in doc['configById'][pid]['paths']:
            m = re.fullmatch(r'(/[\w/]+)\.(\w+)(\[\d+\])?', path['value'])
            assert m, path['value']
            topic, field, index = m.groups()
            fields = get_message(PUBLISHED[topic]).get_fields_and_field_types()
            assert field in fields, path['value']
            assert (index is not None) == fields[field].startswith('sequence'), path['value']
            if path['enabled']:
                enabled.add(topic)
    assert {'/speed', '/speed_ref', '/d1_hat', '/iq'} <= enabled
