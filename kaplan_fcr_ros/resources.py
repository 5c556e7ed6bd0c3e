"""
Where the shipped files are: the unit files, the turbine characteristic, the requirement
editions, the programmes, the ROS parameter file, the sample bag and the launch files.

An installed package (a wheel from ``pip install .`` or ``python -m build``, or a colcon
build) carries them as package data in ``kaplan_fcr_ros/data/`` (``setup.py`` copies the
clone's ``config/``, ``bags/`` and ``launch/`` there), found through
:mod:`importlib.resources`. A source checkout used in place (``pip install -e .``,
``colcon build --symlink-install``, the test suite) has no such folder: its top level holds
the same folders, and is used instead.
"""

from importlib import resources
from pathlib import Path

#: The folders of the clone's top level that every install carries (setup.py copies them).
SHIPPED_FOLDERS = ('config', 'bags', 'launch')
#: The package-data folder inside the installed package.
DATA_FOLDER = 'data'


def data_root():
    """The folder holding ``config/``, ``bags/`` and ``launch/`` (a :class:`Path`)."""
    shipped = resources.files('kaplan_fcr_ros').joinpath(DATA_FOLDER)
    if shipped.is_dir():
        if not isinstance(shipped, Path):  # a zip import: the files are not on disk
            raise RuntimeError(f'kaplan_fcr_ros: package data {shipped} is not a folder on '
                               'disk; install the package unpacked (pip install)')
        return shipped
    # A source checkout: the package's folder lies in the clone's top level.
    return Path(__file__).resolve().parent.parent


def shipped_file(relative):
    """The path of a shipped file, e.g. ``shipped_file('config/units/study_unit.yaml')``."""
    return data_root() / relative


__all__ = ['DATA_FOLDER', 'SHIPPED_FOLDERS', 'data_root', 'shipped_file']
