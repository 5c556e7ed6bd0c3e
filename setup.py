"""
Packaging for pip (``pip install .``, ``python -m build``) and for colcon (ament_python).

The clone's ``config/``, ``bags/`` and ``launch/`` are copied into the built package as
``kaplan_fcr_ros/data/`` (package data, found through ``importlib.resources``:
kaplan_fcr_ros/resources.py) and installed beside it in ``share/kaplan_fcr_ros/`` (where ROS
tools look for the launch and parameter files). The node executables go to
``lib/kaplan_fcr_ros/`` (``ros2 run``); pip also puts ``kaplan-fcr`` and the nodes in
``bin/``. Dependency ranges are in setup.cfg, the tested pins in requirements.txt.
"""

import os
import shutil
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py as _build_py

package_name = 'kaplan_fcr_ros'
HERE = Path(__file__).resolve().parent
#: Copied into the package as package data (kaplan_fcr_ros/resources.py: SHIPPED_FOLDERS).
SHIPPED_FOLDERS = ('config', 'bags', 'launch')
#: Node executables for ``ros2 run`` (ros2_run/: the same entry points as below).
NODES = ('fcr_injector', 'fcr_governor', 'kaplan_plant', 'fcr_evaluator', 'mcap_recorder',
         'plc_bridge', 'kaplan-fcr')


def shipped_files(folder):
    """Every regular file under ``folder`` (relative paths), caches and hidden files aside."""
    found = []
    for root, dirs, names in os.walk(HERE / folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith('.') and d != '__pycache__')
        for name in sorted(names):
            if not name.startswith('.') and not name.endswith('.pyc'):
                found.append((Path(root) / name).relative_to(HERE).as_posix())
    return found


def data_files():
    """``share/kaplan_fcr_ros/<folder>/...`` for every shipped file, grouped by folder."""
    groups = {}
    for folder in SHIPPED_FOLDERS:
        for path in shipped_files(folder):
            groups.setdefault(f'share/{package_name}/{os.path.dirname(path)}', []).append(path)
    return [
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('lib/' + package_name, [f'ros2_run/{name}' for name in NODES]),
        *sorted(groups.items()),
    ]


class build_py(_build_py):
    """Also copy the shipped folders into the built package as ``kaplan_fcr_ros/data``."""

    def run(self):
        super().run()
        if getattr(self, 'editable_mode', False):
            return  # used in place: resources.py finds the clone's own folders
        target = Path(self.build_lib) / package_name / 'data'
        if target.exists():
            shutil.rmtree(target)
        for folder in SHIPPED_FOLDERS:
            for path in shipped_files(folder):
                dest = target / path
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(HERE / path, dest)


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files(),
    cmdclass={'build_py': build_py},
    zip_safe=False,
    maintainer='kaplan_fcr_ros developers',
    maintainer_email='kaplan-fcr-ros@example.invalid',
    description='Nordic FCR prequalification test bench: ROS 2 nodes around a simulated '
                'Kaplan unit',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'kaplan-fcr = kaplan_fcr_ros.cli:main',
            'fcr_injector = kaplan_fcr_ros.ros.injector:main',
            'fcr_governor = kaplan_fcr_ros.ros.governor:main',
            'kaplan_plant = kaplan_fcr_ros.ros.plant:main',
            'fcr_evaluator = kaplan_fcr_ros.ros.evaluator:main',
            'mcap_recorder = kaplan_fcr_ros.ros.recorder:main',
            'plc_bridge = kaplan_fcr_ros.ros.modbus_bridge:main',
        ],
    },
)
