"""
Issue 15: the governor contract for per-message and own-clock governors (docs/governor.md),
governor and plant timing judged in real time, and every bag the bench writes scored offline
as it was scored live.

The governors: the README's example (per-message), test/governors/faulty_governor.py
(per-message with a fault) and test/governors/own_clock_governor.py (the example's law on its
own timer, with stall, best-effort and exit faults). Real-time assertions are on injected
faults large enough to be unambiguous on a loaded 2-core machine: a 150 ms stall is 15 ticks,
1.5 times the 100 ms limit; a 0.7 s plant stop is 7 times it. Domain offsets 80 (one after
another, a namespace each) and 81 (the second of two graphs at once).
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import claim_wait, domain_base

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.bag.tso_csv import export_bag, read_tso_csv
from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.timing import loop_timing
from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request

ROOT = Path(__file__).resolve().parent.parent
BASE_DOMAIN = domain_base()
D = BASE_DOMAIN + 80
OWN_CLOCK = ROOT / 'test' / 'governors' / 'own_clock_governor.py'
FAULTY = ROOT / 'test' / 'governors' / 'faulty_governor.py'
EXAMPLE = ROOT / 'examples' / 'simple_governor.py'


def _env(domain_id):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


class Governor:
    """An external governor process in namespace ``ns`` (stopped at the end)."""

    def __init__(self, script, ns, *params, args=(), domain_id=D):
        cmd = [sys.executable, str(script), *args, '--ros-args', '-r', f'__ns:=/{ns}']
        for p in params:
            cmd += ['-p', p]
        self.proc = subprocess.Popen(cmd, env=_env(domain_id), stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)

    def __enter__(self):
        return self

    def __exit__(self, *_exc):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture(scope='module')
def replay_csv(tmp_path_factory):
    """8 s of frequency (50 Hz +- 0.05 Hz, 1 rad/s): a short real-time run with rows."""
    path = tmp_path_factory.mktemp('freq') / 'freq.csv'
    t = np.arange(0, 8.05, 0.1)
    np.savetxt(path, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    return path


def _sine():
    # 15 s of the FCR-N 10 s sine (1500 ticks): long enough to pass the first-second probes.
    return make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=15)


def _launch(request, ns, tmp_path, domain_id=D, **kw):
    return launch(request, namespace=ns, domain_id=domain_id, out=tmp_path / ns, bag_name='bag',
                  claim_wait_s=claim_wait(), progress=False, **kw)


# -- stepped mode: one setpoint per frequency message, detected in the first second --------

@pytest.mark.parametrize('rate', [100.0, 50.0])
def test_an_own_clock_governor_is_refused_in_stepped_mode_within_the_first_second(
        tmp_path, rate):
    # Before: the lockstep ran at the governor's pace and scored its wall-clock integrator
    # against the sim-time plant: 1.052 MW and pass at 50 Hz (issue 15), exit 0.
    ns = f'oc{int(rate)}'
    with Governor(OWN_CLOCK, ns, f'rate_hz:={rate}'):
        result = _launch(_sine(), ns, tmp_path, governor='external')
    assert result.returncode == 1 and not result.complete
    assert result.message.startswith('governor contract: own_clock_governor published '
                                     'setpoint')
    assert 'a governor on its own clock' in result.message
    assert '--mode realtime' in result.message
    assert result.status['state'] == 'failed' and result.status['ticks'] <= 100  # first s
    assert result.results is None or result.results['evaluable'] is False


@pytest.mark.parametrize('fault,tick', [('double', 0), ('extra_nan', 500)])
def test_a_governor_answering_twice_or_an_extra_nan_fails_the_stepped_run_named(
        tmp_path, fault, tick):
    # Before: 7 000 setpoints for 3 500 ticks scored FAIL with notes [] (double), and an
    # extra NaN at tick 500 recorded and passed.
    ns = f'f_{fault}'
    with Governor(FAULTY, ns, args=[fault]):
        result = _launch(_sine(), ns, tmp_path, governor='external')
    assert result.returncode == 1 and not result.complete
    # The extra setpoint is seen as a second answer, or, when the lockstep has sent the next
    # tick before it arrived (the plant answered the first one already), by what it is: for
    # 'double' a second answer one tick later, for 'extra_nan' a NaN at tick 501.
    second = re.match(r'governor contract: faulty_governor published setpoint (\d+) on '
                      rf'/{ns}/governor/gv_setpoint for (\d+) frequency message\(s\): a '
                      r'second answer to frequency message (\d+) \(two setpoints for one '
                      r'message\)', result.message)
    # Or, for 'double' at tick 0, in the probe pause before tick 1 (core/contract.PROBE_TICKS):
    # its second answer to message 0 then comes while every message is answered, and is
    # named as an extra setpoint in the pause (seen in CI on a loaded machine).
    paused = re.match(r'governor contract: faulty_governor published setpoint (\d+) on '
                      rf'/{ns}/governor/gv_setpoint for (\d+) frequency message\(s\): while '
                      r'the bench paused', result.message)
    if second:
        assert tick <= int(second.group(3)) <= tick + 1, result.message
    elif paused and fault == 'double':
        assert int(paused.group(1)) == int(paused.group(2)) + 1, result.message
    else:
        assert fault == 'extra_nan', result.message
        assert result.message.startswith(
            'governor contract: faulty_governor published a setpoint that is NaN or inf (nan) '
            f'on /{ns}/governor/gv_setpoint at tick 501'), result.message
    # score of the bag: the failed run is not evaluable, as live
    js = tmp_path / 'score.json'
    assert cli_main(['score', str(result.bag), '--json', str(js)]) == 3
    (offline,) = json.loads(js.read_text())
    assert offline['evaluable'] is False
    assert any("run/status is 'failed'" in n for n in offline['notes'])


def test_a_nan_setpoint_fails_the_run_naming_the_tick(tmp_path):
    with Governor(FAULTY, 'f_nan', args=['nan']):  # its 50th answer (tick 49) is NaN
        result = _launch(_sine(), 'f_nan', tmp_path, governor='external')
    assert result.returncode == 1
    assert result.message == (
        'governor contract: faulty_governor published a setpoint that is NaN or inf (nan) on '
        '/f_nan/governor/gv_setpoint at tick 49 (t = 0.49 s): a setpoint must be finite, 0 to '
        '1 pu')


@pytest.mark.parametrize('fault,words', [
    ('offset', ['faulty_governor did not start at the operating point',
                "setpoint 0.6500 pu at t = 0.00 s (setpoint 0), the operating point's 0.6000 pu"]),
    ('local', ['faulty_governor did not respond to the test signal: its setpoint moved at '
               'most 0 pu']),
])
def test_a_governor_off_the_operating_point_or_in_local_mode_is_named_live_and_offline(
        tmp_path, fault, words):
    # Before: the plant settled at the offset governor's first setpoint (0.65: another
    # operating point, scored as if it were 0.6), and a governor in local mode was scored
    # "FAIL linearity 1.0, |F| 0.000", exit 0, nothing said about the governor (issue 24).
    ns = f'f_{fault}'
    request = make_request('fcr-n-sine:10', 0.6, 0.04, stop_s=15)  # Y0 the governor's 0.6
    with Governor(FAULTY, ns, args=[fault]):
        result = _launch(request, ns, tmp_path, governor='external')
    assert result.returncode == 0 and result.complete, result.message
    live = result.results
    assert live['evaluable'] is False and live['setpoints']['within_limits'] is False
    for w in words:
        assert w in ' '.join(live['notes']), live['notes']
    # The plant started at the operating point (Y0 0.6: 0.6 pu GV), not at the governor's.
    gv = read_bag(result.bag).topics[f'/{ns}/plant/gv_position'][1]
    assert gv[0] == pytest.approx(0.6, abs=1e-12)
    js = tmp_path / 'score.json'
    assert cli_main(['score', str(result.bag), '--json', str(js)]) == 3
    (offline,) = json.loads(js.read_text())
    assert offline['setpoints'] == live['setpoints'] and offline['notes'] == live['notes']


def test_check_governor_applies_the_same_rule_to_an_own_clock_governor():
    # Before: check-governor said "wrong rate" only at the end of the sequence, while launch
    # accepted the governor; now both refuse it with the same contract message.
    with Governor(OWN_CLOCK, 'chk_oc'):
        check = subprocess.run([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'check-governor',
                                '--domain-id', str(D), '--namespace', 'chk_oc', '--strict'],
                               capture_output=True, text=True, timeout=120, env=_env(D))
    assert check.returncode == 1
    assert ('FAIL: governor contract: own_clock_governor published setpoint 2 on '
            '/chk_oc/governor/gv_setpoint for 1 frequency message(s)') in check.stdout
    assert 'a governor on its own clock' in check.stdout


# -- real time: each plant tick uses the latest setpoint received; timing judged ----------

def test_a_50_hz_own_clock_governor_in_real_time_is_judged_by_the_latest_setpoint_rule(
        tmp_path, replay_csv):
    # Before: 1 752 setpoints for 3 500 ticks passed with nothing said.
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    with Governor(OWN_CLOCK, 'rt50', 'rate_hz:=50.0'):
        result = _launch(request, 'rt50', tmp_path, governor='external', mode='realtime')
    assert result.returncode == 0, result.message
    gov = result.results['timing']['governor']
    ticks = gov['ticks']
    assert ticks == len(request.signal.f)
    # 50 Hz against 100 Hz ticks: one setpoint per two ticks, so about half the plant ticks
    # reuse the setpoint of the tick before (+-15 % of the ticks for a loaded machine).
    assert 0.35 * ticks < gov['setpoints'] < 0.65 * ticks
    assert 0.35 * ticks < gov['ticks_without_fresh_setpoint'] < 0.65 * ticks
    assert gov['pairing'] == 'arrival order'  # it echoes no tick id
    assert gov['name'] == 'own_clock_governor'
    assert result.metadata['governor']['kind'] == 'external'
    assert result.metadata['governor']['nodes'] == ['own_clock_governor']
    (pub,) = result.metadata['governor']['setpoint_publishers']
    assert pub['reliability'] == 'reliable' and pub['durability'] == 'volatile'


def test_an_own_clock_governor_publishing_before_the_run_has_those_plant_ticks_left_out(
        tmp_path, replay_csv):
    # A PLC publishes from its start; the plant ticks from its first setpoint, so it ran
    # during the graph's settle, before the first frequency. Before: those power samples were
    # paired with the first frequency ticks (the response shifted by as many ticks).
    from kaplan_fcr_ros.evaluation.recordings import load_bag
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    with Governor(OWN_CLOCK, 'rtearly', 'early:=true', 'load:=0.6'):
        result = _launch(request, 'rtearly', tmp_path, governor='external', mode='realtime')
    assert result.returncode == 0 and result.complete, result.message
    plant = result.results['timing']['plant']
    early = plant['ticks_before_run']
    assert early >= 20, plant  # at least 0.2 s of the 0.5 s settle (a loaded machine)
    assert plant['start_delay_s'] is not None and plant['start_delay_s'] <= 0.02
    t, signals, _meta, notes = load_bag(result.bag)
    assert any(f'{early} tick(s) before the first frequency' in n for n in notes), notes
    bag = read_bag(result.bag)
    _stamps, raw = bag.topics[bag.find_topic('plant/power')]
    n = len(t)
    assert n == len(request.signal.f) or n >= 0.95 * len(request.signal.f)
    np.testing.assert_array_equal(signals['power_mw'], raw[early:early + n])
    js = tmp_path / 'score.json'
    cli_main(['score', str(result.bag), '--json', str(js)])
    (offline,) = json.loads(js.read_text())
    for key in ('evaluable', 'passed', 'timing'):
        assert offline.get(key) == result.results.get(key), key
    # the live evaluator waited for the plant's samples before the run too: the same rows
    assert [(r['requirement'], r['value']) for r in offline['results']] == \
        [(r['requirement'], r['value']) for r in result.results['results']]


def test_an_own_clock_governor_stalling_150_ms_is_not_evaluable_with_its_figures(
        tmp_path, replay_csv):
    # Before: stalls of 150 ms every 100 publishes passed with |F| 0.084 and no note.
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    with Governor(OWN_CLOCK, 'rtstall', 'stall_every:=100', 'stall_s:=0.15'):
        result = _launch(request, 'rtstall', tmp_path, governor='external', mode='realtime')
    assert result.returncode == 0, result.message
    final = result.results
    assert final['evaluable'] is False
    gov = final['timing']['governor']
    assert gov['within_limits'] is False
    assert gov['age_max_s'] >= 0.14  # a 150 ms stall: the plant held one setpoint that long
    note = next(n for n in final['notes'] if 'own_clock_governor did not keep real time' in n)
    assert 'ms old (at most 100 ms allowed)' in note and 'setpoint latency median' in note


def test_a_governor_that_exits_mid_run_is_reported_exited_at_once(tmp_path, replay_csv):
    # Before: the plant ran 5 s on a frozen setpoint, then "published nothing for 5.0 s".
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    with Governor(OWN_CLOCK, 'rtexit', 'exit_after:=300') as gov:
        result = _launch(request, 'rtexit', tmp_path, governor='external', mode='realtime')
        assert gov.proc.wait(timeout=10) == 0
    assert result.returncode == 1
    assert result.message.startswith('own_clock_governor exited: its node left the graph at '
                                     'tick')
    assert 'last setpoint' in result.message
    # ended within the 1 s governor limit of its last setpoint (300 at 100 Hz: about 3 s),
    # not at the end of the 8 s signal
    assert result.status['ticks'] < 300 + 100 + 150


def test_a_silent_governor_fails_within_the_short_limit_naming_its_last_setpoint(
        tmp_path, replay_csv):
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    mark = tmp_path / 'published_150'
    with Governor(OWN_CLOCK, 'rtkill', f'touch_file:={mark}', 'touch_after:=150') as gov:
        proc = gov.proc

        def kill_later():
            # SIGKILL once it has published 150 setpoints (1.5 s into the run at 100 Hz).
            # Before: 4 s after its start, which under load came before the run's first tick.
            deadline = time.monotonic() + 60
            while not mark.exists() and time.monotonic() < deadline:
                time.sleep(0.01)
            proc.kill()
        import threading
        threading.Thread(target=kill_later, daemon=True).start()
        result = _launch(request, 'rtkill', tmp_path, governor='external', mode='realtime',
                         governor_timeout_s=0.5)
    assert result.returncode == 1
    # A killed process stays on the graph until DDS's lease runs out: it is silent.
    assert ('own_clock_governor published nothing on /rtkill/governor/gv_setpoint' in
            result.message or 'own_clock_governor exited' in result.message), result.message
    assert 'last setpoint' in result.message
    assert result.status['ticks'] < len(request.signal.f)


def test_a_best_effort_publisher_is_refused_naming_the_incompatible_qos(tmp_path, replay_csv):
    # Before: "published nothing for 5.1 s"; the cause only in a node log.
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    with Governor(OWN_CLOCK, 'rtbe', 'best_effort:=true'):
        result = _launch(request, 'rtbe', tmp_path, governor='external', mode='realtime')
    assert result.returncode == 1
    assert result.message == ('own_clock_governor offers /rtbe/governor/gv_setpoint with '
                              'best-effort reliability; the bench subscribes reliable '
                              '(incompatible QoS: RELIABILITY): publish it reliable')


def _pids_of(text, module):
    out = subprocess.run(['ps', '-ww', '-eo', 'pid=,args='], capture_output=True,
                         text=True).stdout
    return [int(line.split()[0]) for line in out.splitlines()
            if text in line and module in line]


def test_a_plant_stopped_0_7_s_in_real_time_is_not_evaluable_named(tmp_path):
    # Before: "0 of 3500 ticks more than 5 ms late", pass, exit 0 (the plant's ticker
    # dropped its lateness; only the injector's was measured).
    csv = tmp_path / 'freq12.csv'
    t = np.arange(0, 12.05, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.6, 0.04)
    out = tmp_path / 'rtplant'
    import threading
    stopped = []

    def stop_plant():
        import warnings
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            pids = _pids_of(str(out / 'ros_bag_logs'), 'kaplan_fcr_ros.ros.plant')
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter('ignore')
                    samples = len(read_bag(out / 'ros_bag').series('plant/power')[1])
            except (ValueError, KeyError, OSError):
                samples = 0
            if pids and samples >= 200:  # the run is 2 s or more in, of 12 s
                os.kill(pids[0], signal.SIGSTOP)
                time.sleep(0.7)
                os.kill(pids[0], signal.SIGCONT)
                stopped.append(pids[0])
                return
            time.sleep(0.2)
    thread = threading.Thread(target=stop_plant, daemon=True)
    thread.start()
    result = launch(request, mode='realtime', layout='multi', namespace='rtplant',
                    domain_id=D, out=out, bag_name='ros_bag', claim_wait_s=claim_wait(),
                    progress=False)
    thread.join(timeout=5)
    assert stopped, 'the plant was not found'
    assert result.returncode == 0, result.message
    final = result.results
    assert final['evaluable'] is False
    plant = final['timing']['plant']
    assert plant['within_limits'] is False and plant['lateness_max_s'] >= 0.5
    assert any(n.startswith('kaplan_plant did not keep real time') or
               'kaplan_plant did not keep real time' in n for n in final['notes'])
    js = tmp_path / 'score.json'
    assert cli_main(['score', str(result.bag), '--json', str(js), '--strict']) == 3
    (offline,) = json.loads(js.read_text())
    assert offline['evaluable'] is False and offline['timing'] == final['timing']


# -- every bag the bench writes scores offline as it scored live --------------------------

MATRIX = [  # (mode, layout, governor): builtin, per-message external, own-clock external
    ('stepped', 'single', 'builtin'), ('stepped', 'multi', 'builtin'),
    ('stepped', 'single', 'example'), ('stepped', 'single', 'own_clock'),
    ('realtime', 'single', 'builtin'), ('realtime', 'multi', 'builtin'),
    ('realtime', 'single', 'example'), ('realtime', 'multi', 'own_clock'),
]


@pytest.mark.parametrize('mode,layout,governor', MATRIX)
def test_every_bag_scores_offline_as_it_scored_live(tmp_path, replay_csv, mode, layout,
                                                    governor):
    # Before: a real-time bag of an external governor: "internal error ... IndexError" in
    # _pair_by_index (its performance-mode topics are empty).
    request = make_request(f'replay:{replay_csv}', 0.6, 0.04)
    ns = f'm_{mode[0]}{layout[0]}_{governor}'
    script = {'example': EXAMPLE, 'own_clock': OWN_CLOCK}.get(governor)
    if script is None:
        result = _launch(request, ns, tmp_path, mode=mode, layout=layout)
    else:
        with Governor(script, ns):
            result = _launch(request, ns, tmp_path, mode=mode, layout=layout,
                             governor='external')
    js = tmp_path / 'score.json'
    code = cli_main(['score', str(result.bag), '--json', str(js)])
    (offline,) = json.loads(js.read_text())
    if mode == 'stepped' and governor == 'own_clock':
        assert result.returncode == 1 and 'governor contract' in result.message
        assert code == 3 and offline['evaluable'] is False  # the failed run, not a verdict
        return
    assert result.returncode == 0 and result.complete, result.message
    live = result.results
    assert code in (0, 3)  # 3: a real-time run the gate finds not evaluable (load)
    for key in ('evaluable', 'passed', 'timing', 'setpoints'):
        assert offline.get(key) == live.get(key), key
    assert live['setpoints']['within_limits'] is True, live['notes']
    assert len(offline['results']) == len(live['results'])
    for a, b in zip(offline['results'], live['results']):
        assert a['requirement'] == b['requirement'] and a['passed'] == b['passed']
        for k in ('value', 'limit', 'margin'):
            if isinstance(a[k], float):
                assert a[k] == pytest.approx(b[k], abs=1e-9), (a['requirement'], k)
            else:
                assert a[k] == b[k]
    # export-csv writes the tick grid (equally spaced DateTimes, the nominal 100 Hz in the
    # name: before, a real-time bag's arrival stamps gave "DateTime ... is not after the
    # previous record" in score and "100.026Hz" in the name), and score reads it back.
    csv = export_bag(result.bag, tmp_path / 'csv')
    assert '_100Hz_' in csv.name, csv.name
    log = read_tso_csv(csv)
    assert np.allclose(np.diff(log.t), 0.01, atol=1e-6)  # the tick grid, in every mode
    scored_t, scored, _meta, _notes = load_bag(result.bag)
    assert len(log.t) == len(scored_t)  # the ticks score scores
    assert np.allclose(log.columns['InsAcPow'], scored['power_mw'], atol=0.005)  # 0.01 MW
    power = log.columns['InsAcPow']
    assert np.isfinite(power).all() and np.isfinite(log.columns['GuideVane']).all()
    js = tmp_path / 'csv.json'
    assert cli_main(['score', str(csv), '--test', f'replay:{csv}', '--capacity', '10',
                     '--json', str(js)]) == 0
    (from_csv,) = json.loads(js.read_text())
    assert from_csv['evaluable'] is True and from_csv['passed'] is None  # a replay: no verdict
    # The same rows as the bag's, to the file's resolution (power 0.01 MW, GV 0.001 %),
    # when the bag's were scored (a loaded machine can fail a real-time run's timing gate,
    # which a CSV does not carry).
    rows = {r['quantity']: r['value'] for r in offline['results']}
    if offline['evaluable']:
        for r in from_csv['results']:
            assert r['value'] == pytest.approx(rows[r['quantity']], abs=0.01), r['quantity']
    if mode == 'realtime':
        assert live['timing']['governor']['pairing'] == (
            'tick id' if governor == 'builtin' else 'arrival order')
        assert result.metadata['governor']['kind'] == (
            'builtin' if governor == 'builtin' else 'external')


# -- the timing core on records made by hand ----------------------------------------------

def _records(sent_s, arrivals_s, ticks_s, used, echo=None, lateness_s=None):
    lateness_s = np.zeros(len(ticks_s)) if lateness_s is None else np.asarray(lateness_s)
    us = lambda x: [int(round(v * 1e6)) for v in x]  # noqa: E731
    return ({'epoch_s': 100.0, 'dt_s': 0.01, 'sent_us': us(sent_s)},
            {'epoch_s': 100.0, 'setpoint_us': us(arrivals_s),
             'echo': list(echo) if echo is not None else [-1] * len(arrivals_s),
             'tick_us': us(ticks_s), 'tick_due_us': us(np.asarray(ticks_s) - lateness_s),
             'used': list(used)})


def test_loop_timing_of_a_50_hz_governor_and_of_a_stall():
    # 100 ticks sent every 10 ms; a 50 Hz governor answers every other tick 3 ms after it;
    # the plant ticks 5 ms after each frequency and uses the latest setpoint arrived.
    sent = np.arange(100) * 0.01
    arrivals = sent[::2] + 0.003
    ticks = sent + 0.005
    used = np.searchsorted(arrivals, ticks, side='right') - 1
    g = loop_timing(*_records(sent, arrivals, ticks, used))['governor']
    assert g['setpoints'] == 50 and g['pairing'] == 'arrival order'
    assert g['latency_max_s'] == pytest.approx(0.003, abs=1e-6)  # 3 ms after its tick
    assert g['ticks_without_fresh_setpoint'] == 50  # ticks 1, 3, ..., 99 reuse the one before
    assert g['age_max_s'] == pytest.approx(0.012, abs=1e-6)  # odd ticks: 10 + 5 - 3 ms
    assert g['duplicates'] == 0
    # the same with the tick id echoed: paired by id, same latency
    g = loop_timing(*_records(sent, arrivals, ticks, used, echo=range(0, 100, 2)))['governor']
    assert g['pairing'] == 'tick id' and g['latency_max_s'] == pytest.approx(0.003, abs=1e-6)
    # a 100 Hz governor answering twice per tick (echo: the same id twice): 100 duplicates
    arrivals = np.sort(np.concatenate([sent + 0.001, sent + 0.002]))
    g = loop_timing(*_records(sent, arrivals, ticks, np.arange(100) * 2 + 1,
                              echo=np.repeat(np.arange(100), 2)))['governor']
    assert g['duplicates'] == 100
    # a plant tick 0.7 s late (a stopped plant): the plant part says so
    lateness = np.zeros(100)
    lateness[50:60] = 0.7 - np.arange(10) * 0.01
    p = loop_timing(*_records(sent, sent + 0.001, ticks, np.arange(100),
                              lateness_s=lateness))['plant']
    assert p['late_ticks'] == 10 and p['lateness_max_s'] == pytest.approx(0.7, abs=1e-6)
