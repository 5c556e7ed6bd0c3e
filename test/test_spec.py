"""
RunSpec (sim/spec.py): one serialisable description of a run, built from a request, a bag's
run/metadata or its own JSON, and turned back into the same request; ``kaplan-fcr run --spec``
re-runs a bag exactly. No ROS graph is started here.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.spec import RunSpec, cut_signal, load_spec
from kaplan_fcr_ros.sim.spec import tested_droop as droop_rule  # (not a pytest test)
from kaplan_fcr_ros.unit_config import DEFAULT_UNIT, UnitConfig

ROOT = Path(__file__).resolve().parent.parent
SIGNAL_TOPICS = ('fcr/frequency', 'governor/gv_setpoint', 'governor/performance_mode_up',
                 'governor/performance_mode_down', 'plant/gv_position', 'plant/runner_angle',
                 'plant/power', 'plant/flow', 'plant/head')


def memory_unit():
    return UnitConfig.load().with_overrides({'waterway.water_time_constant_s': 0.8,
                                             'governor.feedback': 'active_power'})


def test_a_request_round_trips_through_json_with_its_in_memory_unit():
    request = make_request('fcr-d-up-ramp', 0.5, 0.08, 0.04, unit=memory_unit(), stop_s=40)
    spec = RunSpec.from_request(request)
    again = RunSpec.from_json(spec.to_json())
    assert again == spec
    rebuilt = again.to_request()
    assert rebuilt.unit.get('waterway.water_time_constant_s') == 0.8
    assert rebuilt.unit.get('governor.feedback') == 'active_power'
    # The same run: metadata (unit dict, operating point, events, options) and signal.
    assert rebuilt.metadata() == request.metadata()
    np.testing.assert_array_equal(rebuilt.signal.f, request.signal.f)
    assert len(rebuilt.signal.f) == 4000  # stop_s 40 s at 10 ms per tick
    assert request.metadata()['options'] == {'stop_s': 40.0}
    json.loads(spec.to_json())  # plain JSON


def test_from_metadata_takes_the_record_as_written_today(tmp_path):
    # A bag as every earlier version wrote it: run/metadata without "options".
    request = make_request('fcr-n-sine:10', 0.75, 0.04)
    result = simulate(request, progress=False)[0]
    assert 'options' not in result.metadata
    bag = tmp_path / 'sine'
    write_run(bag, result)
    spec = RunSpec.from_bag(bag)
    assert spec == RunSpec.from_metadata(result.metadata)
    assert spec.test == 'fcr-n-sine:10' and spec.options == {}
    assert spec.operating_point == request.op.to_dict()
    assert spec.characteristic == str(request.unit.characteristic_path)
    # The unit dict is kept as recorded (its relative characteristic path resolves the same).
    assert spec.to_request().metadata() == result.metadata


def test_rerunning_a_bag_gives_bit_identical_signals(tmp_path):
    # kaplan-fcr run --spec BAG: the in-process run of the bag's own metadata.
    # Cut at 45 s the ramp test is not evaluable (its later windows are missing): exit 3.
    out = tmp_path / 'runs'
    assert main(['run', 'fcr-d-down-ramp', '--load', '0.7', '--droop', '0.08',
                 '--fcr-n-droop', '0.04', '--stop', '45', '--set',
                 'governor.feedback=tabulated_guide_vane', '--set',
                 'waterway.compensation_time_constant_s=1.2', '--out', str(out)]) == 3
    (first,) = out.iterdir()
    assert main(['run', '--spec', str(first), '--out', str(out)]) == 3
    second = out / (first.name + '_2')
    # --spec is the whole run: other test options are refused before anything runs (exit 2).
    assert main(['run', '--spec', str(first), '--load', '0.5', '--out', str(out)]) == 2
    assert main(['run', '--spec', str(first), 'fcr-n-step', '--out', str(out)]) == 2
    assert main(['run', '--out', str(out)]) == 2  # neither a test nor --spec
    assert sorted(p.name for p in out.iterdir()) == [first.name, second.name]
    a, b = read_bag(first), read_bag(second)
    for topic in SIGNAL_TOPICS:
        va, vb = a.series(topic)[1], b.series(topic)[1]
        assert len(va) == 4500, topic
        np.testing.assert_array_equal(np.asarray(vb), np.asarray(va), err_msg=topic)
    assert b.metadata == a.metadata
    assert b.results['results'] == a.results['results']
    # A spec JSON file re-runs the same.
    spec_file = tmp_path / 'spec.json'
    spec_file.write_text(RunSpec.from_bag(first).to_json(indent=1))
    assert RunSpec.load(spec_file) == RunSpec.from_bag(first)
    meta_file = tmp_path / 'metadata.json'  # a run/metadata record is a spec too
    meta_file.write_text(json.dumps(a.metadata))
    assert RunSpec.load(meta_file) == RunSpec.from_bag(first)
    # An option cuts a recorded run shorter.
    changed = RunSpec.from_bag(first).with_(options={'stop_s': 10})
    assert changed.to_request().signal.f.shape == (1000,)


def test_a_replay_bag_reruns_from_its_own_frequency(tmp_path):
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 20, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.6, 0.04)
    result = simulate(request, progress=False)[0]
    bag = tmp_path / 'replay'
    write_run(bag, result)
    csv.unlink()  # the source is gone: the bag's recorded frequency is the signal
    rerun = simulate(RunSpec.from_bag(bag).to_request(), progress=False)[0]
    for key in result.signals:
        np.testing.assert_array_equal(rerun[key], result[key], err_msg=key)
    assert rerun.metadata['test'] == result.metadata['test']


def test_stop_s_cuts_the_signal_and_is_checked():
    full = make_request('fcr-n-step', 0.6, 0.04)
    short = make_request('fcr-n-step', 0.6, 0.04, stop_s=35)
    assert len(short.signal.f) == 3500
    np.testing.assert_array_equal(short.signal.f, full.signal.f[:3500])
    assert cut_signal(full.signal, 1e6) is full.signal  # longer than the signal: all of it
    for bad in (0, -1, float('nan'), True, 'x'):
        with pytest.raises(InputError, match='stop_s'):
            make_request('fcr-n-step', stop_s=bad)
    spec = RunSpec.from_request(full)
    with pytest.raises(InputError, match='options.stop_s'):
        spec.with_(options={'stop_s': -3})
    with pytest.raises(InputError, match='unknown option'):
        spec.with_(options={'stopp_s': 3})


def test_what_cannot_be_rerun_is_refused_naming_it(tmp_path):
    with pytest.raises(InputError, match='no unit, operating_point'):
        RunSpec.from_metadata({'test': 'fcr-n-step', 'kind': 'step'}, 'bag X: run/metadata')
    with pytest.raises(InputError, match='not valid JSON'):
        RunSpec.from_json('{"unit": ')
    spec = RunSpec.from_request(make_request('fcr-n-step'))
    data = spec.to_dict()
    data['colour'] = 'red'
    with pytest.raises(InputError, match='unknown key'):
        RunSpec.from_json(json.dumps(data))
    with pytest.raises(InputError, match='no such file'):
        RunSpec.load(tmp_path / 'missing.json')
    # A field log imported from CSV has no unit: not a simulated run.
    shutil.copytree(ROOT / 'bags' / 'grid_frequency_1h', tmp_path / 'grid')
    with pytest.raises(InputError, match='no unit'):
        RunSpec.from_bag(tmp_path / 'grid')
    assert main(['run', '--spec', str(tmp_path / 'grid')]) == 2


def test_a_unit_file_elsewhere_keeps_its_characteristic(tmp_path, monkeypatch):
    # A unit file in another folder naming the shipped characteristic by an absolute path,
    # and one next to its own copy of the characteristic (relative path).
    shipped = UnitConfig.load().characteristic_path
    (tmp_path / 'chars').mkdir()
    shutil.copy(shipped, tmp_path / 'chars' / 'mine.npz')
    text = DEFAULT_UNIT.read_text()
    unit_file = tmp_path / 'unit.yaml'
    unit_file.write_text(text.replace(str(UnitConfig.load().get('unit.characteristic')),
                                      'chars/mine.npz'))
    unit = UnitConfig.load(unit_file)
    assert unit.characteristic_path == (tmp_path / 'chars' / 'mine.npz').resolve()
    spec = RunSpec.from_request(make_request('fcr-n-step', unit=unit))
    monkeypatch.chdir(ROOT)  # elsewhere: the spec still finds it
    back = spec.unit_config()
    assert back.characteristic_path == unit.characteristic_path
    assert back.to_dict() == unit.to_dict()  # kept as the unit file gave it


def test_one_tested_droop_rule():
    # The tested product's droop (docs/requirements.md): FCR-N's for the FCR-N step and
    # sine and for replay, FCR-D's for FCR-D ramps (also beside FCR-N) and sines.
    from kaplan_fcr_ros.cli import bag_name
    from kaplan_fcr_ros.ros.common import operating_point
    for test, fcr_n, expected in (('fcr-n-step', None, 0.03), ('fcr-n-sine:40', None, 0.03),
                                  ('fcr-d-up-ramp', 0.05, 0.03), ('fcr-d-down-sine:40', None,
                                                                  0.03)):
        request = make_request(test, 0.6, 0.03, fcr_n)
        assert droop_rule(request.test, request.op) == expected
        assert RunSpec.from_request(request).droop == expected
        assert operating_point(request)['droop'] == expected
        assert bag_name(request.unit, request.test, request.op).endswith('Ep0.03')
    # dP_theo of a combination ramp is FCR-D's at its droop (8 %), with FCR-N beside it.
    from kaplan_fcr_ros.model.unit import UnitModel
    ramp = make_request('fcr-d-up-ramp', 0.6, 0.08, 0.04)
    assert ramp.capacity_mw() == UnitModel(ramp.unit).capacity_mw('fcr-d-up', 0.6, 0.08, 0.04)


def test_node_parameters_build_the_spec(tmp_path):
    # What ros/common.run_spec makes of a node's parameters: the whole spec (JSON or a
    # file), or the flat parameters of a node started by hand, as make_request builds them.
    from kaplan_fcr_ros.ros.common import RUN_PARAMETERS, run_spec
    flat = {name: default for name, (default, _unit, _text) in RUN_PARAMETERS.items()}
    flat.update(test='fcr-n-sine:40', load=0.75, droop=0.04,
                unit_overrides=['waterway.water_time_constant_s=0.8'])
    by_hand = run_spec(flat)
    expected = RunSpec.from_request(make_request(
        'fcr-n-sine:40', 0.75, 0.04,
        unit=UnitConfig.load().with_overrides({'waterway.water_time_constant_s': 0.8})),
        mode='stepped')
    assert by_hand == expected
    whole = RunSpec.from_request(make_request('fcr-d-up-ramp', 0.45, unit=memory_unit()),
                                 mode='realtime')
    assert run_spec(dict(flat, run_spec=whole.to_json())) == whole  # flat ones ignored
    path = tmp_path / 'run_spec.json'
    path.write_text(whole.to_json())
    assert load_spec(str(path)) == whole
    in_process = whole.with_(mode='in-process')
    assert run_spec(dict(flat, run_spec=in_process.to_json())).mode == 'stepped'


def test_unique_dir_moved_and_no_import_cycle():
    from kaplan_fcr_ros import cli, paths
    assert cli.unique_dir is paths.unique_dir  # the old import keeps working
    # The launcher no longer imports the command line.
    code = ('import sys, kaplan_fcr_ros.ros.launcher; '
            'print("kaplan_fcr_ros.cli" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == 'False'


@pytest.mark.parametrize('test, product', [('fcr-n-step', 'fcr-n'), ('fcr-n-sine:40', 'fcr-n'),
                                           ('fcr-d-up-ramp', 'fcr-d-up'),
                                           ('fcr-d-down-sine:40', 'fcr-d-down')])
def test_the_tested_droop_is_one_rule_for_operating_points_and_their_dicts(test, product):
    # FCR-D tests with FCR-N beside them (fcr_n_droop 0.04) test the FCR-D droop (0.08);
    # FCR-N tests test FCR-N's. The dict form (results, bags, campaigns) gives the same.
    from kaplan_fcr_ros.model.unit import OperatingPoint
    from kaplan_fcr_ros.core.diagnosis import _tested_droop
    from kaplan_fcr_ros.signals.catalog import parse_test
    from kaplan_fcr_ros.sim.spec import product_droop, tested_droop
    spec = parse_test(test)
    op = OperatingPoint(0.6, fcr_n_droop=0.04,
                        fcr_d_droop=0.0 if product == 'fcr-n' else 0.08)
    expected = 0.04 if product == 'fcr-n' else 0.08
    assert tested_droop(spec, op) == expected
    assert product_droop(spec.product, op.to_dict()) == expected
    assert _tested_droop({'product': product, 'operating_point': op.to_dict()}) == expected
    # A dict without the product's droop (a CSV test given no --droop): None, not 0.
    assert product_droop(product, {'load_gv': 0.6}) is None
    assert product_droop(product, None) is None
