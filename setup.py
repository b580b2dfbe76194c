"""
ament_python build of aerostate_ros (same layout as ros2/demos demo_nodes_py).

colcon runs this for `colcon build`; `pip install -e .` uses it for the
development venv (see Makefile). Executables land in lib/aerostate_ros/
(setup.cfg) so that `ros2 run aerostate_ros <name>` finds them.
"""

from glob import glob
import os
import re

from setuptools import find_packages, setup

package_name = 'aerostate_ros'
here = os.path.dirname(os.path.abspath(__file__))


def read_version():
    """Return the version, read (not imported) from aerostate_ros/__init__.py."""
    with open(os.path.join(here, package_name, '__init__.py'), encoding='utf-8') as f:
        match = re.search(r'^__version__\s*=\s*[\'"]([^\'"]+)[\'"]', f.read(), re.M)
    if not match:
        raise RuntimeError('no __version__ in aerostate_ros/__init__.py')
    return match.group(1)


def files(pattern):
    """Files (not directories) matching a glob relative to this file, sorted."""
    found = glob(os.path.join(here, pattern), recursive=True)
    return sorted(os.path.relpath(p, here) for p in found if os.path.isfile(p))


def aircraft_package_data():
    """
    List the JSBSim aircraft definitions under aerostate_ros/sim/aircraft/, as package data.

    Listed explicitly (relative to the aerostate_ros package) so that it works
    whether or not the setuptools in use understands '**' in package_data.
    """
    pkg_dir = os.path.join(here, package_name)
    return sorted(
        os.path.relpath(os.path.join(here, p), pkg_dir)
        for p in files(os.path.join(package_name, 'sim', 'aircraft', '**', '*.xml'))
    )


setup(
    name=package_name,
    version=read_version(),
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    package_data={package_name: aircraft_package_data()},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', files('config/*.yaml') + files('config/*.json')),
        ('share/' + package_name + '/launch', files('launch/*.launch.py')),
        ('share/' + package_name + '/bags', files('bags/*.mcap')),
    ],
    # Runtime dependencies are pinned in requirements.txt (development venv)
    # and declared in package.xml (rosdep); none are repeated here so that
    # `colcon build` and `pip install -e . --no-deps` never resolve anything.
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='aerostate_ros maintainers',
    maintainer_email='maintainers@aerostate.invalid',
    description='Goman-Khrabrov unsteady aerodynamics: model, EKF estimation '
                'of the separation variable, and a ROS 2 node.',
    license='Apache-2.0',
    keywords=['ROS'],
    classifiers=[
        'Intended Audience :: Developers',
        'License :: OSI Approved :: Apache Software License',
        'Programming Language :: Python',
        'Topic :: Scientific/Engineering',
    ],
    python_requires='>=3.10',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'aerostate = aerostate_ros.cli:main',
            'estimator = aerostate_ros.ros:estimator_main',
        ],
    },
)
