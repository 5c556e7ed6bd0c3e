"""
A bag of an interrupted or failed run is never scored as a verdict, and bags of our own
simulated plant are not put through the field-logger plausibility checks.

Attacks on the merged product: (1) `kaplan-fcr launch fcr-n-sine:10`, Ctrl-C at 61 %, then
`kaplan-fcr score` of its bag said "pass", exit 0, although the launcher had said
incomplete; (2) `kaplan-fcr run fcr-d-up-ramp --load 0.3 --droop 0.08 --set
governor.lfsm_droop=0.02` said FAIL live and `score` of its bag "not evaluable: implausible
power 32.52 MW". The injector's last ``run/status`` tells a finished run (``done`` with its
tick count) from one that is not (``running``, ``failed``; ros/injector.py). Bags are written
as the recorder writes them (test_bag_alignment.write_bag) from the in-process fcr-n-sine:10
run: 20 000 ticks, a pass (test_ros_graph: the graph equals the in-process run).
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.score import score_run
from test_bag_alignment import write_bag

TICKS = 20_000
RUNNING = {'state': 'running', 'ticks': TICKS}
DONE = {'state': 'done', 'ticks': TICKS}


@pytest.fixture
def run(sine10_run):
    """The in-process fcr-n-sine:10 run at Y0 = 0.75, 4 % (conftest.py: simulated once)."""
    return sine10_run


def first(run, n):
    return {s: np.arange(len(run.t)) < n for s in run.signals}


def scored(path):
    t, signals, meta, _notes = load_bag(path)
    return score_run(t, signals, meta)


def test_a_finished_run_with_its_status_scores_as_before(run, tmp_path):
    # Control: the same data with a "done" status are the pass the run is.
    result = scored(write_bag(tmp_path / 'done', run, status=[RUNNING, DONE]))
    assert result.evaluable and result.passed is True


@pytest.mark.parametrize('last', [RUNNING, {'state': 'failed', 'ticks': TICKS,
                                            'reason': 'watchdog'}])
def test_an_interrupted_or_failed_run_is_not_evaluable(run, tmp_path, last):
    # 12 240 of 20 000 ticks (61 %, the attack's cut): more than enough sine periods remain
    # for a fit, so only the status can tell.
    path = write_bag(tmp_path / 'cut', run, keep=first(run, 12_240), status=[RUNNING, last])
    result = scored(path)
    assert not result.evaluable and result.passed is False
    assert result.notes[-1] == (f"run incomplete: its last run/status is {last['state']!r} "
                                '(12240 of 20000 ticks recorded): an interrupted or failed '
                                'run is not scored')
    js = tmp_path / 'r.json'
    assert main(['score', str(path), '--json', str(js)]) == 3
    assert main(['score', str(path), '--strict', '--json', str(js)]) == 3
    (doc,) = json.loads(js.read_text())
    assert doc['evaluable'] is False and doc['passed'] is False


def test_done_with_ticks_missing_at_the_end_is_incomplete(run, tmp_path):
    path = write_bag(tmp_path / 'short', run, keep=first(run, 19_000), status=[RUNNING, DONE])
    result = scored(path)
    assert not result.evaluable
    assert result.notes[-1] == 'run incomplete: 19000 of 20000 ticks recorded'


def test_simulated_bags_are_not_checked_as_field_logs(tmp_path):
    # LFSM-U with 2 % droop adds far more than 3 x dP_theo below 49.5 Hz: the ramp reaches
    # what the field plausibility band (median +- 3 dP_theo) calls implausible. Live and
    # offline verdicts of our own plant must agree.
    js = tmp_path / 'r.json'
    code = main(['run', 'fcr-d-up-ramp', '--load', '0.3', '--droop', '0.08', '--set',
                 'governor.lfsm_droop=0.02', '--out', str(tmp_path / 'runs'), '--json', str(js)])
    (live,) = json.loads(js.read_text())
    assert code == 0 and live['evaluable'] is True
    (bag,) = (tmp_path / 'runs').iterdir()
    assert main(['score', str(bag), '--json', str(js)]) == 0
    (offline,) = json.loads(js.read_text())
    assert offline['evaluable'] is True and offline['passed'] == live['passed']
    assert offline['results'] == live['results']


@pytest.mark.parametrize('late', [True, False])
def test_a_realtime_run_rejected_as_incomplete_still_gives_its_timing(run, late):
    # CI once: a loaded real-time run whose recorder missed samples was rejected offline as
    # incomplete before its timing was looked at, so the offline result lacked the `timing`
    # block and the "real time not kept" note that the live evaluator gave.
    timing = {'ticks': TICKS, 'late_threshold_s': 0.005, 'late_ticks': 1603 if late else 40,
              'late_share': (1603 if late else 40) / TICKS, 'lateness_max_s': 1.3 if late
              else 0.02}
    incomplete = f'run incomplete: 19000 of {TICKS} ticks recorded'
    meta = dict(run.metadata, mode='realtime', timing=timing, incomplete=incomplete)
    result = score_run(run.t, run.signals, meta)
    assert result.evaluable is False and result.passed is False and result.results == []
    assert result.timing['within_limits'] is (not late)
    assert result.timing['late_ticks'] == timing['late_ticks']
    if late:  # both reasons, the gate's first (as the live evaluator gives it)
        assert result.notes[0].startswith('real time not kept: 1603 of 20000 ticks')
        assert result.notes[1:] == [incomplete]
    else:
        assert result.notes == [incomplete]
