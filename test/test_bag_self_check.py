"""
Bags checked against themselves (issue 27 item 7): a bench run's ``run/metadata`` must carry
what its claimed kind is scored from, and its kind must be the one its events are of; ``dt_s``
must be a tick the bench can have. Each doctored bag is refused by ``score`` and by
``launch --spec`` (both read it through bag/reader.check_run_metadata) with exit 2 and the key
named, never a traceback. Before: no or empty events gave "internal error (a bug)" KeyError
'ramps', a ramp bag claiming to be a step KeyError 'windows', a ramp bag claiming to be a sine
was scored as a sine (FAIL, linearity 4.7), and dt_s 1e-12 "Maximum allowed size exceeded".
Numbers beyond any run's range (a capacity of 1e12 MW, a load of 3 pu, a ramp at -1e9 s or
to 5000 Hz) are refused the same way.

The bags are a 60 s in-process FCR-D up ramp and a 30 s FCR-N sine, their metadata edited.
"""

import copy

import pytest

from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.sim import make_request, simulate


@pytest.fixture(scope='module')
def runs():
    return simulate([make_request('fcr-d-up-ramp', 0.45, 0.04, stop_s=60),
                     make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=30)], progress=False)


CASES = [
    ('no events', 0, {'events': KeyError}, "key 'events.ramps' is None; expected the ramps a "
     'ramp test is scored on'),
    ('empty events', 0, {'events': {}}, "key 'events.ramps' is None"),
    ('a ramp claiming to be a sine', 0, {'kind': 'sine', 'test': 'fcr-n-sine:10',
                                         'period_s': 10},
     "key 'kind' is 'sine'; expected the kind its events are of (events.kind is 'ramp')"),
    ('a ramp claiming to be a step', 0, {'kind': 'step', 'test': 'fcr-n-step'},
     "key 'kind' is 'step'; expected the kind its events are of (events.kind is 'ramp')"),
    ('a step without windows', 0, {'kind': 'step', 'test': 'fcr-n-step', 'events': {}},
     "key 'events.windows' is None; expected the hold windows a step test is scored on"),
    ('a tick of 1e-12 s', 0, {'dt_s': 1e-12}, "key 'dt_s' is 1e-12; expected a tick from "
     '0.0001 to 1 s'),
    ('a sine without its period', 1, {'period_s': None}, "key 'period_s' is None; expected "
     'the sine period (s), > 0'),
    # numbers out of any run's range (issue 27 item 7): before, scored as they stood
    ('a capacity of 1e12 MW', 0, {'capacity_mw': 1e12},
     "key 'capacity_mw' is 1000000000000.0; expected MW, 0 to 10 000"),
    ('a negative capacity', 1, {'capacity_mw': -3.9},
     "key 'capacity_mw' is -3.9; expected MW, 0 to 10 000"),
    ('a period of 1e9 s', 1, {'period_s': 1e9},
     "key 'period_s' is 1000000000.0; expected s, 0.001 to 100 000"),
    ('a load of 3 pu', 1, {'operating_point': {'load_gv': 3.0, 'fcr_n_droop': 0.04,
                                               'fcr_d_droop': 0.0, 'lfsm': False,
                                               'mode_shift': True}},
     "key 'operating_point.load_gv' is 3.0; expected a GV opening in pu, 0 to 1"),
    ('a negative droop', 1, {'operating_point': {'load_gv': 0.75, 'fcr_n_droop': -0.04,
                                                 'fcr_d_droop': 0.0, 'lfsm': False,
                                                 'mode_shift': True}},
     "key 'operating_point.fcr_n_droop' is -0.04; expected a droop in pu, 0 to 1"),
    ('a ramp that starts at -1e9 s', 0, {'events': 'ramp_start'},
     "key 'events.ramps[0].start_s' is -1000000000.0; expected a time in s, 0 to 1e+06"),
    ('a ramp to 5000 Hz', 0, {'events': 'ramp_target'},
     "key 'events.ramps[0].target_hz' is 5000.0; expected a frequency in Hz, 45 to 55"),
]


@pytest.mark.parametrize('case,which,changes,words', CASES, ids=[c[0] for c in CASES])
def test_a_doctored_bag_is_refused_naming_the_key_by_score_and_launch_spec(
        runs, tmp_path, capsys, case, which, changes, words):
    run = copy.deepcopy(runs[which])
    for key, value in changes.items():
        if value is KeyError:
            run.metadata.pop(key)
        elif value == 'ramp_start':
            run.metadata['events']['ramps'][0]['start_s'] = -1e9
        elif value == 'ramp_target':
            run.metadata['events']['ramps'][0]['target_hz'] = 5000.0
        else:
            run.metadata[key] = value
    bag = str(write_run(tmp_path / 'bag', run))
    assert cli_main(['score', bag]) == 2
    err = capsys.readouterr().err
    assert f'bag {bag}: run/metadata: {words}' in err, err
    assert 'internal error' not in err and 'Traceback' not in err
    assert cli_main(['launch', '--spec', bag, '--out', str(tmp_path / 'runs')]) == 2
    err = capsys.readouterr().err
    assert words in err and 'internal error' not in err, err


def test_the_bench_s_own_bags_pass(runs, tmp_path):
    for run in runs:
        bag = str(write_run(tmp_path / run.metadata['kind'], run))
        assert cli_main(['score', bag]) in (0, 3)  # scored (cut short: not evaluable)


def test_a_second_mcap_dropped_into_a_bag_or_a_topic_under_two_namespaces_is_refused(
        runs, tmp_path, capsys):
    import shutil

    import yaml
    # Before: the file was merged into the bag by channel id and scored as one run, and the
    # second namespace's power gave an IndexError.
    ramp = runs[0]
    bag = write_run(tmp_path / 'bag', ramp)
    other = write_run(tmp_path / 'other', ramp, namespace='second')
    (extra,) = other.glob('*.mcap')
    shutil.copy(extra, bag / 'dropped.mcap')
    assert cli_main(['score', str(bag)]) == 2
    (own,) = [p.name for p in bag.glob('*.mcap') if p.name != 'dropped.mcap']
    assert (f'bag {bag}: dropped.mcap is not one of the files its metadata.yaml lists ({own}): '
            'a file of another run?') in capsys.readouterr().err
    # Listed in metadata.yaml as the bag's own (a split bag's files share their channels),
    # its channel ids name the topics of another namespace: files of two runs.
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info['rosbag2_bagfile_information']['relative_file_paths'].append('dropped.mcap')
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(info))
    assert cli_main(['score', str(bag)]) == 2
    err = capsys.readouterr().err
    assert f'bag {bag}: dropped.mcap: channel 1 is /run/metadata in one file of the bag and ' \
        '/second/run/metadata in another: files of different runs' in err, err
    assert 'internal error' not in err
