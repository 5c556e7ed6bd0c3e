"""
Runs scored as one come from one device (issue 24 item 2): ``score`` refuses, exit 2 naming
both, to merge the periods of a sine set (or the tests of a campaign) recorded from different
governors, modes or units, and to count a period twice. Before, a stepped ROS-node 10 s run,
a real-time PLC 10 s run and a 15 s run became one F(jw), the 10 s period twice, no warning.

The bags are in-process runs of the FCR-N 10 s and 15 s sines cut at 15 s (the set is not
evaluable either way: the assertions are on what is refused), their metadata doctored as a
graph run's would read.
"""

import copy

import pytest

from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.core.document import check_one_device, device_of
from kaplan_fcr_ros.core.recording import Recording
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.sim import make_request, simulate


@pytest.fixture(scope='module')
def sines():
    requests = [make_request(f'fcr-n-sine:{p}', 0.75, 0.04, stop_s=15) for p in (10, 15)]
    return simulate(requests, progress=False)


def _bag(tmp_path, run, name, **meta):
    run = copy.deepcopy(run)
    run.metadata.update(meta)
    return str(write_run(tmp_path / name, run))


NODE = {'kind': 'external', 'name': 'vendor_governor'}
PLC = {'kind': 'external', 'name': 'plc_bridge'}


@pytest.mark.parametrize('second,differ', [
    (dict(governor=PLC, mode='stepped'), 'name'),
    (dict(governor=NODE, mode='realtime'), 'mode'),
    (dict(governor=None, mode='in-process'), 'governor, name, mode'),
])
def test_a_sine_set_of_two_devices_is_refused_naming_both(tmp_path, sines, capsys, second,
                                                          differ):
    a = _bag(tmp_path, sines[0], 'a', governor=NODE, mode='stepped')
    b = _bag(tmp_path, sines[1], 'b', **second)
    assert cli_main(['score', a, b]) == 2
    err = capsys.readouterr().err
    assert f'fcr-n sine set: {a} (external governor vendor_governor, mode stepped) and {b} (' \
        in err, err
    assert f'differ in {differ}: runs of different governors, modes or units are not scored ' \
        'as one' in err


def test_a_sine_set_with_one_period_twice_or_another_unit_is_refused(tmp_path, sines, capsys):
    a = _bag(tmp_path, sines[0], 'a', governor=NODE, mode='stepped')
    again = _bag(tmp_path, sines[0], 'again', governor=NODE, mode='stepped')
    assert cli_main(['score', a, again]) == 2
    err = capsys.readouterr().err
    assert f'fcr-n sine set: the 10 s period twice ({a} and {again}); keep one of them' in err
    other = copy.deepcopy(sines[1].metadata['unit'])
    other['unit']['rated_power_mw'] = 50.0
    b = _bag(tmp_path, sines[1], 'b', governor=NODE, mode='stepped', unit=other)
    assert cli_main(['score', a, b]) == 2
    assert 'differ in unit' in capsys.readouterr().err


def test_one_device_passes_and_single_tests_of_several_devices_are_scored_apart(
        tmp_path, sines):
    a = _bag(tmp_path, sines[0], 'a', governor=NODE, mode='stepped')
    b = _bag(tmp_path, sines[1], 'b', governor=NODE, mode='stepped')
    assert cli_main(['score', a, b]) == 3  # one set, cut short: not evaluable, not refused
    recs = [Recording.from_file(p) for p in (a, b)]
    check_one_device(recs, 'set')  # no error
    assert device_of(recs[0].metadata)['name'] == 'vendor_governor'
    with pytest.raises(InputError, match='campaign x: .* differ in mode'):
        check_one_device([recs[0], Recording(None, None, dict(recs[1].metadata,
                                                              mode='realtime'))],
                         'campaign x')


def test_a_real_time_sine_set_keeps_each_period_s_timing_gates(tmp_path, sines):
    # Issue 24: score of a PLC sine set dropped "timing" from results.json (ramps kept it).
    import json
    timing = {'ticks': 1500, 'late_ticks': 0, 'late_threshold_s': 0.005,
              'lateness_max_s': 0.002}
    bags = [_bag(tmp_path, run, f'p{i}', governor=PLC, mode='realtime', timing=timing)
            for i, run in enumerate(sines)]
    js = tmp_path / 'set.json'
    assert cli_main(['score', *bags, '--json', str(js)]) == 3  # cut short: not evaluable
    (scored,) = json.loads(js.read_text())
    periods = scored['timing']['periods']
    assert [p['period_s'] for p in periods] == [10.0, 15.0]
    assert all(p['within_limits'] is True and p['ticks'] == 1500 for p in periods)


def test_a_campaign_of_bags_names_the_unit_its_recordings_say(tmp_path, sines, capsys):
    # Issue 24 item 2: `score DIR --out` of bench bags wrote "Field campaign" and `unit:
    # null`. The bags say which unit they are of (run/metadata `unit`): the document says it
    # (`recorded_unit`), and the report calls them recorded runs, not a field campaign.
    import json
    for run in sines:
        _bag(tmp_path / 'bags', run, run.metadata['test'].replace(':', '_'), governor=NODE,
             mode='stepped')
    out = tmp_path / 'out'
    assert cli_main(['score', str(tmp_path / 'bags'), '--out', str(out)]) in (0, 3)
    document = json.loads((out / 'results.json').read_text())
    assert document['recorded_unit']['name'] == 'study_unit'
    assert document['recorded_unit']['rated_power_mw'] == sines[0].metadata['unit']['unit'][
        'rated_power_mw']
    assert document['field_data'] is False and document['unit'] is None  # no --unit given
    html = (out / 'report.html').read_text()
    assert 'Campaign of recorded runs <b>campaign</b> of unit <b>study_unit</b> (as its ' \
        'recordings say)' in html
    assert 'Field campaign' not in html
