"""Build script of the ipc_lmi ROS 2 package (ament_python)."""
from glob import glob

from setuptools import setup

PACKAGE = 'ipc_lmi'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=['ipc_control', 'ipc_sim'],
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
        (f'share/{PACKAGE}/urdf', glob('urdf/*')),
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
            'plant = ipc_sim.plant_node:main',
            'identify = ipc_sim.identify_cli:main',
            'controller = ipc_control.controller_node:main',
            'gain_service = ipc_control.gain_service_node:main',
            'design = ipc_control.design_cli:main',
            'record = ipc_control.record_node:main',
            'analyze = ipc_control.analyze_cli:main',
            'report = ipc_control.report_cli:main',
            'param = ipc_control.param_cli:main',
        ],
    },
)
