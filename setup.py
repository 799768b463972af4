"""ament_python package definition of team_control."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'team_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         sorted(glob('config/*.yaml')) + ['config/fastdds.xml']),
        ('share/' + package_name + '/config/sweeps', sorted(glob('config/sweeps/*.yaml'))),
    ],
    package_data={package_name: ['py.typed']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='team_control developers',
    maintainer_email='dev@team-control.local',
    description='Optimal team control of UAVs in a moving virtual ellipsoid (ROS 2).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'team-control = team_control.cli:main',
            'ellipsoid_planner = team_control.ros.planner_node:main',
            'uav_controller = team_control.ros.controller_node:main',
            'uav_controllers = team_control.ros.controller_group:main',
            'kinematic_simulator = team_control.ros.simulator_node:main',
            'flight_recorder = team_control.ros.recorder_node:main',
        ],
    },
)
