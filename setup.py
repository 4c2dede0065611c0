"""Build script of the ipc_lmi ROS 2 package (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ipc_lmi'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['ipc_lmi', 'ipc_control', 'ipc_control.*', 'ipc_sim',
                                    'ipc_sim.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')
         + glob('config/*.json')),
        (f'share/{PACKAGE}/urdf', glob('urdf/*')),
        (f'share/{PACKAGE}/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ipc_lmi developers',
    maintainer_email='ipc-lmi@example.com',
    description='LMI state-feedback balancing of a pendulum on a pybullet wheeled robot.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant = ipc_sim.plant.node:main',
            'identify = ipc_control.cli.identify:main',
            'controller = ipc_control.nodes.controller:main',
            'gain_service = ipc_control.nodes.gain_service:main',
            'design = ipc_control.cli.design:main',
            'record = ipc_control.nodes.record:main',
            'analyze = ipc_control.cli.analyze:main',
            'report = ipc_control.cli.report:main',
            'param = ipc_control.cli.param:main',
            'relay = ipc_control.nodes.relay:main',
            'sweep = ipc_control.cli.sweep:main',
            'foxglove = ipc_control.nodes.foxglove:main',
        ],
    },
)
