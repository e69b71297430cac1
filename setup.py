"""ament_python set-up of ceva_ros."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'ceva_ros'

# Node executables: ``ros2 run ceva_ros <name>`` starts ``ceva_ros.nodes.<name>:main``.
NODE_EXECUTABLES = (
    'plant_emulator',
    'detector',
    'open_detector',
    'close_detector',
    'damping_identifier',
    'timing_controller',
    'ecu_timing_generator',
    'bag_recorder',
    'lockstep_clock',
    'valve',
)

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML', 'rosbags'],
    zip_safe=True,
    maintainer='ceva_ros developers',
    maintainer_email='ceva-ros@example.com',
    description='Emulated camless engine valve actuator (CEVA) test bench for ROS 2 Jazzy.',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'scipy', 'mcap', 'mcap-ros2-support'],
                    'fast': ['numba']},
    entry_points={
        'console_scripts': [
            'ceva-bench = ceva_ros.cli:main',
        ] + [f'{n} = ceva_ros.nodes.{n}:main' for n in NODE_EXECUTABLES],
    },
)
