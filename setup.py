"""
Build script of the ament_python package piezo_motor_ros.

The layout (ament index marker, package.xml, config and launch files under
share/piezo_motor_ros, console scripts in lib/piezo_motor_ros via setup.cfg) is what
`ros2 run` and `launch_ros` look up; test/test_colcon_layout.py proves it.
"""

from glob import glob
import os

from setuptools import Extension
from setuptools import find_packages
from setuptools import setup

PACKAGE_NAME = 'piezo_motor_ros'

# The one place that lists executables: `ros2 run piezo_motor_ros <name>` finds each one in
# lib/piezo_motor_ros, and test/test_colcon_layout.py checks every entry (present, `--help`).
CONSOLE_SCRIPTS = [
    'simulate = piezo_motor_ros.simulate:main',
    'sim_node = piezo_motor_ros.sim_node:main',
    'controller_node = piezo_motor_ros.controller_node:main',
    'demo = piezo_motor_ros.demo:main',
    'record = piezo_motor_ros.recording:main',
    'analyze = piezo_motor_ros.analyze:main',
    'reproduce_paper = piezo_motor_ros.reproduce_paper:main',
]

HERE = os.path.dirname(os.path.abspath(__file__))


def _data_glob(pattern):
    # Relative paths, as colcon and pip both run setup.py from the package root; sorted so
    # that builds are reproducible.
    return sorted(os.path.relpath(p, HERE) for p in glob(os.path.join(HERE, pattern)))


setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    ext_modules=[
        Extension(
            'piezo_motor_ros._stepper',
            sources=['piezo_motor_ros/_stepper.c'],
            # exp() and sqrt() need not set errno (nothing reads it): sqrt becomes one
            # instruction without a library fallback (measured 1.03x at high preload, bitwise
            # the same results)
            extra_compile_args=['-O3', '-fno-math-errno'],
        ),
    ],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', _data_glob('config/*.yaml')),
        ('share/' + PACKAGE_NAME + '/launch', _data_glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest only for a package that declares it here (package.xml's
    # test_depend is not read for that); without it, unittest finds none of the tests
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='piezo_motor_ros maintainers',
    maintainer_email='maintainers@users.noreply.piezomotorros.example',
    description='Simulated piezoelectric stick-slip rotary motor for ROS 2 Jazzy.',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={
        'console_scripts': CONSOLE_SCRIPTS,
    },
)
