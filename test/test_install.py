"""
The package as users install it: a wheel built with ``python -m build`` from the clone's
files, installed with its declared dependencies into a new venv (no system or clone site
packages), then run from an empty folder (issue 17).

- The wheel is built from a copy of the files git tracks (and new files not ignored), so a
  file the build needs but git does not hold fails here, and the build leaves nothing in the
  clone.
- The dependencies come from a wheelhouse (``pip download`` of the wheel's declared
  requirements, constrained to requirements.txt's pins), kept in ``~/.cache/kaplan_fcr_ros``
  per content of requirements.txt and setup.cfg: the first session fetches them from the
  package index, later ones install with ``--no-index``. A requirement missing from
  setup.cfg is missing from the venv, and the commands fail.
- Every command runs in the new venv's Python under an audit hook that ends the process
  (exit 99, naming the path) when anything opens, lists or imports a path inside the clone.

ROS domain ids: ``KFR_TEST_DOMAIN_BASE`` + 72 (test_ros_graph's scheme).
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import claim_env, domain_base, metadata_counts

from kaplan_fcr_ros.resources import SHIPPED_FOLDERS

ROOT = Path(__file__).resolve().parent.parent
BASE_DOMAIN = domain_base()
WHEELHOUSE_ROOT = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache')) / \
    'kaplan_fcr_ros' / 'test_wheelhouse'

#: Runs a command of the installed package with an audit hook refusing the clone's files.
GUARD = r'''
import os, sys
CLONE = os.path.realpath(sys.argv[1])
EVENTS = {'open', 'os.listdir', 'os.scandir', 'os.chdir', 'import'}

def refuse(event, args):
    if event not in EVENTS or not args:
        return
    path = args[0] if event != 'import' else (args[1] if len(args) > 1 else None)
    if isinstance(path, int) or path is None:
        return
    try:
        path = os.path.realpath(os.fsdecode(path))
    except (TypeError, ValueError):
        return
    if path == CLONE or path.startswith(CLONE + os.sep):
        os.write(2, f'clone file read: {event} {path}\n'.encode())
        os._exit(99)

sys.addaudithook(refuse)
what = sys.argv[2]
if what == 'cli':
    from kaplan_fcr_ros.cli import main
    sys.exit(main(sys.argv[3:]))
if what == 'resources':
    import hashlib, json
    from importlib import resources
    import kaplan_fcr_ros
    from kaplan_fcr_ros.resources import data_root
    from kaplan_fcr_ros.unit_config import DEFAULT_UNIT, PACKAGE_ROOT
    data = resources.files('kaplan_fcr_ros').joinpath('data')
    found = {}
    for rel in sys.argv[3:]:
        item = data.joinpath(*rel.split('/'))
        found[rel] = hashlib.sha256(item.read_bytes()).hexdigest() if item.is_file() else None
    print(json.dumps({'package': kaplan_fcr_ros.__file__, 'data_root': str(data_root()),
                      'package_root': str(PACKAGE_ROOT), 'default_unit': str(DEFAULT_UNIT),
                      'files': found}))
'''


def _sources():
    """The clone's files a build may use: tracked, or new and not ignored (git)."""
    done = subprocess.run(['git', '-C', str(ROOT), 'ls-files', '-z', '--cached', '--others',
                           '--exclude-standard'], capture_output=True, check=True)
    return [p for p in done.stdout.decode().split('\0') if p and (ROOT / p).is_file()]


def _shipped():
    """Every file setup.py ships as package data (relative paths), from the clone."""
    return sorted(p for p in _sources() if p.split('/')[0] in SHIPPED_FOLDERS)


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'VIRTUAL_ENV', 'PYTHONHOME', 'PYTHONSTARTUP')}
    env.update(extra)
    return env


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    """``(venv, wheel)``: the wheel built from a copy of the clone, installed in a new venv."""
    tmp = tmp_path_factory.mktemp('install')
    src = tmp / 'src'
    for rel in _sources():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    dist = tmp / 'dist'
    subprocess.run([sys.executable, '-m', 'build', '--wheel', '--no-isolation', '--outdir',
                    str(dist), str(src)], check=True, capture_output=True, cwd=tmp)
    (wheel,) = dist.glob('kaplan_fcr_ros-*.whl')
    key = hashlib.sha256((ROOT / 'requirements.txt').read_bytes()
                         + (ROOT / 'setup.cfg').read_bytes()).hexdigest()[:16]
    house = WHEELHOUSE_ROOT / key
    if not (house / '.complete').exists():
        house.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, '-m', 'pip', 'download', '--quiet', '--dest',
                        str(house), '--constraint', str(ROOT / 'requirements.txt'),
                        str(wheel)], check=True, capture_output=True)
        (house / wheel.name).unlink(missing_ok=True)
        (house / '.complete').write_text('')
    venv = tmp / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    subprocess.run([sys.executable, '-m', 'pip', '--python', str(venv / 'bin' / 'python'),
                    'install', '--quiet', '--no-index', '--find-links', str(house),
                    '--no-compile', str(wheel)], check=True, capture_output=True,
                   env=_clean_env())
    return venv, wheel


def _run(venv, cwd, *args, timeout=900):
    return subprocess.run([str(venv / 'bin' / 'python'), '-c', GUARD, str(ROOT), *args],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=_clean_env(**claim_env(), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))


def test_wheel_ships_every_data_file(installed, tmp_path):
    venv, wheel = installed
    shipped = _shipped()
    # The shipped set is what the code needs: the study unit, its characteristic, both
    # editions, the study programme, the ROS parameters, the sample bag, the launch files.
    for needed in ('config/units/study_unit.yaml', 'config/characteristics/synthetic_kaplan.npz',
                   'config/requirements/2023.yaml', 'config/requirements/2025.yaml',
                   'config/programmes/study.yaml', 'config/ros/study_params.yaml',
                   'bags/grid_frequency_1h/metadata.yaml', 'launch/kaplan_fcr.launch.py',
                   'launch/fastdds_loopback.xml'):
        assert needed in shipped
    done = _run(venv, tmp_path, 'resources', *shipped)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    site = str(venv / 'lib')
    assert report['package'].startswith(site)
    assert report['data_root'].startswith(site) and report['data_root'].endswith('/data')
    assert report['package_root'] == report['data_root']
    assert report['default_unit'] == report['data_root'] + '/config/units/study_unit.yaml'
    expected = {rel: hashlib.sha256((ROOT / rel).read_bytes()).hexdigest() for rel in shipped}
    assert report['files'] == expected
    # ros2 run's places: share/ for launch and parameter files, lib/<package>/ for nodes.
    share = venv / 'share' / 'kaplan_fcr_ros'
    assert (share / 'package.xml').read_bytes() == (ROOT / 'package.xml').read_bytes()
    assert (share / 'launch' / 'kaplan_fcr.launch.py').is_file()
    assert (venv / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'kaplan_fcr_ros').is_file()
    for node in ('fcr_injector', 'fcr_governor', 'kaplan_plant', 'fcr_evaluator',
                 'mcap_recorder', 'plc_bridge', 'kaplan-fcr'):
        assert os.access(venv / 'lib' / 'kaplan_fcr_ros' / node, os.X_OK), node


def test_node_executable_for_ros2_run(installed, tmp_path):
    """``lib/kaplan_fcr_ros/kaplan_plant`` runs the venv's package (no venv on PATH): a bad
    flat parameter is refused by the node's own validation, naming it."""
    venv, _ = installed
    env = _clean_env(PATH='/usr/bin:/bin', ROS_DOMAIN_ID=str(BASE_DOMAIN + 72))
    done = subprocess.run([str(venv / 'lib' / 'kaplan_fcr_ros' / 'kaplan_plant'),
                           '--ros-args', '-p', 'load:=7.0'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    # The node's own message for an out-of-range load (ros/common.py, the flat parameters).
    assert (done.returncode, done.stdout.strip()) == (
        2, 'node: error: load: 7 pu GV opening, expected between 0 and 1'), done.stderr[-2000:]
    done = subprocess.run([str(venv / 'lib' / 'kaplan_fcr_ros' / 'kaplan-fcr'), '--version'],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and '0.1.0' in done.stdout + done.stderr


def test_run_and_launch_from_an_empty_folder(installed, tmp_path):
    venv, _ = installed
    done = _run(venv, tmp_path, 'cli', 'run', 'fcr-n-sine:10', '--json', 'run.json')
    assert done.returncode == 0, done.stderr[-3000:]
    (row,) = json.loads((tmp_path / 'run.json').read_text())
    # The same run in the clone's venv (conftest's cli_run does it too): a pass at Y0 0.6.
    assert row['status'] == 'pass', row['status']
    (bag,) = (tmp_path / 'runs').iterdir()
    assert (bag / 'metadata.yaml').is_file()
    # A short stepped graph run from the same folder, on the installed nodes: cut at 4 s
    # (--stop), 400 ticks, too short for the two stationary periods a sine needs, so the
    # verdict is "not evaluable" and the exit code 3 (README, exit codes).
    done = _run(venv, tmp_path, 'cli', 'launch', 'fcr-n-sine:10', '--stop', '4',
                '--domain-id', str(BASE_DOMAIN + 72), '--namespace', 'inst_launch',
                '--out', 'graph', '--json', 'launch.json')
    assert done.returncode == 3, done.stderr[-3000:]
    assert '400 ticks, stepped single' in done.stdout, done.stdout[-3000:]
    (row,) = json.loads((tmp_path / 'launch.json').read_text())
    assert (row['test'], row['status']) == ('fcr-n-sine:10', 'not evaluable')
    (gbag,) = (tmp_path / 'graph').iterdir()
    counts, _duration, _total = metadata_counts(gbag)
    for topic in ('fcr/frequency', 'governor/gv_setpoint', 'plant/power', 'plant/gv_position'):
        assert counts[f'/inst_launch/{topic}'] == 400, (topic, counts)
