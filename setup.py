"""ament_python package definition for pmsm_control.

Every executable is installed into ``lib/pmsm_control`` (see setup.cfg), which is
where ``ros2 run pmsm_control <executable>`` looks for it.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'pmsm_control'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.yaml')),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.dbc') +
         glob('config/*.xml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/config/gains', glob('config/gains/*.yaml')),
        # named gain sets that are directories (one file per law, as tune writes them)
        *[('share/' + PACKAGE + '/' + d, glob(d + '/*.yaml') + glob(d + '/*.md'))
          for d in sorted(p.rstrip('/') for p in glob('config/gains/*/'))],
        ('share/' + PACKAGE + '/config/motors', glob('config/motors/*.yaml')),
        ('share/' + PACKAGE + '/config/drives', glob('config/drives/*.yaml')),
        ('share/' + PACKAGE + '/foxglove', glob('foxglove/*.json')),   # layouts (README)
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pmsm_control maintainers',
    maintainer_email='pmsm_control@example.com',
    description='BNTSMC+FTDO speed control of PMSM drives for ROS 2 Jazzy',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'experiment = pmsm_control.experiments.cli:main',
            'robustness = pmsm_control.experiments.cli_robustness:main',
            'tune = pmsm_control.tune.cli:main',
            'design = pmsm_control.design.cli:main',
            'speed_controller = pmsm_control.nodes.speed_controller:main',
            'drive_bridge = pmsm_control.nodes.drive_bridge:main',
            'motor_sim = pmsm_control.nodes.motor_sim:main',
            'mcap_recorder = pmsm_control.nodes.mcap_recorder:main',
            'replay = pmsm_control.nodes.replay:main',
            'analyze = pmsm_control.logs.analyze:main',
            'closed_loop = pmsm_control.bringup.closed_loop:main',
            'drive_stack = pmsm_control.nodes.drive_stack:main',
            'identify = pmsm_control.nodes.identify:main',
            'soak = pmsm_control.soak.cli:main',
        ],
    },
)
