"""
The governor plug-in contract (issue 7, item 5), with governors that do the minimum:
test/governors/setpoint_only_governor.py publishes only ``governor/gv_setpoint``.

- The performance-mode topics are optional: a bag without them scores (Requirement 13 not
  evaluable, with a note; everything else scored) and exports to CSV.
- ``check-governor`` judges sign and static droop on settled holds (a slow integrating governor
  passes, an inverted one fails) and hands the governor back in the steady state it started
  from (a run after the check equals a run on a freshly started governor).

- ``check-governor`` as a conformance test of each product (issue 24): the operating point
  handed per phase, FCR-N dead band, FCR-D thresholds and droops, the tick echo and the
  performance modes, with a governor written from the docs and the same with faults.

ROS domain ids: ``domain(50)`` to ``domain(59)`` (test_ros_graph's scheme).
"""

import json
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.bag.tso_csv import export_bag, read_tso_csv
from kaplan_fcr_ros.bag.writer import BagWriter
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.topics import (BOOL, FLOAT64, FREQUENCY, GV_POSITION, PERF_DOWN, PERF_UP,
                                   POWER, RUN_METADATA)

from conftest import claim_wait
from test_ros_graph import ROOT, domain, env_for, signals_of

GOVERNOR = ROOT / 'test' / 'governors' / 'setpoint_only_governor.py'


def _governor(domain_id, namespace, *params):
    """Start the setpoint-only governor (``params``: ``name:=value``) under ``namespace``."""
    args = [a for p in params for a in ('-p', p)]
    return subprocess.Popen([sys.executable, str(GOVERNOR), '--ros-args', *args,
                             '-r', f'__ns:=/{namespace}'], env=env_for(domain_id))


def _stop(proc):
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=10)


def _check(domain_id, namespace, *extra):
    """``kaplan-fcr check-governor``; returns the completed process and its stats."""
    check = subprocess.run([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'check-governor',
                            '--namespace', namespace, '--domain-id', str(domain_id), *extra],
                           capture_output=True, text=True, timeout=300, env=env_for(domain_id),
                           cwd=ROOT)
    stats = dict(re.findall(r'^(\w+): (\S+)$', check.stdout, re.M))
    return check, stats


# -- Optional mode topics, without ROS: a bag as the recorder leaves it ------------------------

@pytest.fixture(scope='module')
def sine_run():
    return simulate(make_request('fcr-n-sine:10', 0.75, 0.04), progress=False)[0]


def _bag_without_modes(path, run, modes):
    """
    The bag the recorder writes for a governor without performance modes: ``declared`` (the
    recorder's case: topics declared, no message), ``absent`` (no such topic) or ``sparse``
    (three messages, not one per tick).
    """
    stamps = np.arange(len(run.t), dtype=np.int64) * 10_000_000
    with BagWriter(path) as bag:
        bag.add_topic('/run/metadata', RUN_METADATA.msgtype)
        bag.write('/run/metadata', 0, cdr.encode_string(json.dumps(run.metadata)))
        for topic in (PERF_UP, PERF_DOWN) if modes != 'absent' else ():
            bag.add_topic('/' + topic.name, BOOL)
        columns = [('/' + t.name, cdr.float64_batch(run[k])) for t, k in (
            (FREQUENCY, 'frequency'), (POWER, 'power_mw'), (GV_POSITION, 'gv_position'))]
        for name, _batch in columns:
            bag.add_topic(name, FLOAT64)
        for k, stamp in enumerate(stamps):
            for name, batch in columns:
                bag.write(name, int(stamp), batch[k].tobytes())
            if modes == 'sparse' and k in (0, 500, 1000):
                bag.write('/' + PERF_UP.name, int(stamp), cdr.bool_batch([k == 500])[0].tobytes())
            if modes == 'cut' and k < len(stamps) - 50:  # a crash cut it 0.5 s early
                for topic in (PERF_UP, PERF_DOWN):
                    bag.write('/' + topic.name, int(stamp), cdr.bool_batch([False])[0].tobytes())
    return path


@pytest.mark.parametrize('modes', ['declared', 'absent', 'sparse'])
def test_a_bag_without_mode_topics_scores_and_exports(tmp_path, sine_run, modes):
    bag = _bag_without_modes(tmp_path / 'bag', sine_run, modes)
    t, signals, meta, notes = load_bag(bag)
    # Before: the empty mode topics cut every signal to 0 samples ("not evaluable").
    assert len(t) == len(sine_run.t) == 20000
    assert 'performance_up' not in signals
    if modes == 'sparse':
        assert any('3 messages for 20000 frequency ticks' in n for n in notes)
    scored = score_run(t, signals, meta).to_dict()
    expected = score_run(sine_run.t, sine_run.signals, sine_run.metadata).to_dict()
    assert scored['evaluable'] and scored['results'] == expected['results']
    assert scored['sine'] == expected['sine']
    assert main(['score', str(bag), '--json', str(tmp_path / 'r.json')]) == 0
    # Before: IndexError in export-csv.
    csv = export_bag(bag, tmp_path / 'csv')
    log = read_tso_csv(csv)
    assert len(log.t) == 20000
    # InsAcPow is written with 2 decimals (0.01 MW): rounding error at most 0.005 MW.
    np.testing.assert_allclose(log.columns['InsAcPow'], sine_run['power_mw'], atol=0.0051)
    up = log.columns['PerfModeUp']
    if modes == 'sparse':  # the three messages at their own ticks, blank elsewhere
        assert np.flatnonzero(np.isfinite(up)).tolist() == [0, 500, 1000]
        assert up[500] == 1 and up[0] == 0
    else:
        assert np.isnan(up).all()
    assert np.isnan(log.columns['PerfModeDown']).all()


def test_mode_topics_cut_short_by_a_crash_are_still_scored(tmp_path, sine_run):
    # One message per tick up to 0.5 s before the end (within OPTIONAL_CUT_S = 2 s): the
    # signals are cut to the common 19 950 ticks and the modes kept, as before.
    bag = _bag_without_modes(tmp_path / 'bag', sine_run, 'cut')
    t, signals, _meta, notes = load_bag(bag)
    assert len(t) == len(signals['performance_up']) == len(signals['power_mw']) == 19950
    assert not signals['performance_up'].any() and not notes


# -- The README's external-governor flow with a setpoint-only governor -------------------------

@pytest.fixture(scope='module')
def external_ramp(tmp_path_factory):
    """The first 6 s of fcr-d-up-ramp on the graph with the setpoint-only governor.

    What the graph adds is the recorder's part (the mode topics declared, never published, a
    setpoint per tick); how such a bag scores over the whole 1050 s ramp is asserted on a bag
    of the same shape below (until issue 22 the whole ramp ran on the graph: 90-110 s)."""
    out = tmp_path_factory.mktemp('ext_ramp')
    d, ns = domain(50), 'p_plugin_ramp'
    governor = _governor(d, ns, 'load:=0.45', 'droop:=0.04')
    try:
        result = launch(make_request('fcr-d-up-ramp', 0.45, 0.04, stop_s=6),
                        governor='external', namespace=ns, domain_id=d, out=out,
                        claim_wait_s=claim_wait())
    finally:
        _stop(governor)
    return result, ns, out


@pytest.fixture(scope='module')
def ramp_run():
    return simulate(make_request('fcr-d-up-ramp', 0.45, 0.04), progress=False)[0]


def test_external_setpoint_only_governor_records_no_mode_messages(external_ramp):
    result, ns, _out = external_ramp
    assert result.returncode == 0, result.message
    _bag, recorded = signals_of(result.bag, ns)
    assert len(recorded['gv_setpoint'][1]) == len(recorded['frequency'][1]) == 600
    assert len(recorded['performance_up'][1]) == 0  # declared by the recorder, never published
    assert len(recorded['performance_down'][1]) == 0
    # Its FCR-N law on an FCR-D up ramp at Y0 0.45 answers the ramp's 49.9 Hz start with
    # 0.05 pu more than the operating point (FCR-D up acts beyond 49.9 Hz only): the start
    # rule names it (issue 24; before, the plant settled at 0.5 and the run was scored as
    # if from there).
    assert not result.results['evaluable']
    assert any('setpoint_only_governor did not start at the operating point: setpoint 0.5000 '
               "pu at t = 0.00 s (setpoint 0), the operating point's 0.4500 pu" in n
               for n in result.results['notes']), result.results['notes']


def test_external_setpoint_only_governor_ramp_is_scored_but_requirement_13(ramp_run, tmp_path):
    # The whole ramp in the shape the recorder leaves it for this governor (mode topics
    # declared, no message): scored offline as the README says (before: "not evaluable",
    # exit 1), row for row as the run's signals without modes score in-process.
    bag = _bag_without_modes(tmp_path / 'bag', ramp_run, 'declared')
    code = main(['score', str(bag), '--json', str(tmp_path / 'scored.json')])
    assert code == 0
    (offline,) = json.loads((tmp_path / 'scored.json').read_text())
    signals = {k: v for k, v in ramp_run.signals.items() if not k.startswith('performance_')}
    live = score_run(ramp_run.t, signals, ramp_run.metadata).to_dict()
    assert offline['evaluable'] and live['evaluable']
    assert offline['results'] == live['results']
    rows = {r['requirement']: r for r in offline['results']}
    assert {'1', '2', '3', 'drop-back', '4', '12', '13'} <= set(rows)
    # Scored: every row but the informational nadir and Requirement 13.
    unscored = {(r['requirement'], r['quantity']) for r in offline['results']
                if r['passed'] is None}
    assert unscored == {('4', 'dP_nadir'), ('13', 'mode_sequence')}
    r13 = [r for r in offline['results'] if r['requirement'] == '13']
    assert len(r13) == 1 and r13[0]['passed'] is None and r13[0]['value'] is None
    assert 'not evaluable' in r13[0]['note']
    assert 'governor/performance_mode_up' in r13[0]['note']
    assert any('Requirement 13 not evaluable' in n for n in offline['notes'])


def test_external_setpoint_only_governor_bag_exports_to_csv(external_ramp, tmp_path):
    result, _ns, _out = external_ramp
    # Before: IndexError (the mode topics hold no message).
    assert main(['export-csv', str(result.bag), '--out', str(tmp_path), '--rate', '10']) == 0
    (csv,) = tmp_path.glob('*.csv')
    log = read_tso_csv(csv)
    assert len(log.t) == 60  # 6 s at 10 Hz
    assert np.isnan(log.columns['PerfModeUp']).all()
    assert np.isfinite(log.columns['ContSetP']).all()
    assert np.isfinite(log.columns['InsAcPow']).all()


# -- check-governor ----------------------------------------------------------------------------

def test_check_governor_passes_a_slow_integrating_governor_and_measures_its_droop():
    # Pure integrating (no proportional part), T_feedback 31 s, droop 4 %. Before: "wrong
    # sign" (50.0 Hz: 0.7500, 49.9 Hz: 0.7553, 50.1 Hz: 0.7501 pu after 4 s holds).
    d, ns = domain(51), 'p_plugin_slow'
    governor = _governor(d, ns, 'load:=0.6', 'droop:=0.08', 'gain:=0.0',
                         'feedback_time_s:=31.0')
    try:
        check, stats = _check(d, ns, '--droop', '0.04', '--load', '0.75')
    finally:
        _stop(governor)
    assert check.returncode == 0, check.stdout + check.stderr
    assert 'wrong sign' not in check.stdout
    # It took the operating point handed (Y0 0.75, 4 %), not its own parameters (0.6, 8 %).
    assert float(stats['setpoint_at_50_hz']) == pytest.approx(0.75, abs=1e-9)
    # Static response: (0.1 Hz / 50 Hz) / 0.04 = 0.05 pu GV either side of 0.75; the levels
    # are the first-order approach's limit (Aitken on 1 s means 5 s apart: exact for this
    # governor, whose approach is one exponential), so 1e-6 pu.
    assert float(stats['setpoint_at_49_9_hz']) == pytest.approx(0.80, abs=1e-6)
    assert float(stats['setpoint_at_50_1_hz']) == pytest.approx(0.70, abs=1e-6)
    assert float(stats['static_droop_gv']) == pytest.approx(0.04, rel=1e-4)
    assert stats['droop_basis'] == 'guide-vane' and float(stats['droop_deviation']) < 1e-4
    assert float(stats['fcr_n_dead_band_hz']) < 1e-5  # no dead band: 10 mHz gives 0.005 pu
    assert stats['restored'] == 'True'
    # A 31 s lag settles to 0.2 % in about three minutes; its limit is known after 16 s (the
    # three means and one more gap): each hold ends there (before: 181 s each).
    assert 16 <= float(stats['hold_49_9_hz_s']) <= 20
    assert 16 <= float(stats['hold_50_1_hz_s']) <= 20


def test_check_governor_fails_an_inverted_slow_governor():
    d, ns = domain(52), 'p_plugin_inverted'
    governor = _governor(d, ns, 'load:=0.6', 'droop:=0.04', 'sign:=-1.0',
                         'feedback_time_s:=10.0')
    try:
        check, _stats = _check(d, ns, '--strict')
    finally:
        _stop(governor)
    assert check.returncode == 1  # --strict (exit-code convention): does not conform
    assert 'FAIL: wrong sign' in check.stdout


def test_check_governor_flags_a_droop_other_than_the_configured_one():
    # A governor on its own settings (it does not read run/operating_point): 8 % where the
    # check hands and expects 4 %. (The example governor reads the operating point, so the
    # check's 4 % reaches it and it conforms: test_ros_graph.)
    d, ns = domain(53), 'p_plugin_droop'
    governor = _governor(d, ns, 'load:=0.6', 'droop:=0.08', 'feedback_time_s:=2.0',
                         'operating_point_topic:=false')
    try:
        check, stats = _check(d, ns, '--droop', '0.04', '--strict')
    finally:
        _stop(governor)
    assert check.returncode == 1  # --strict (exit-code convention): does not conform
    assert float(stats['static_droop_gv']) == pytest.approx(0.08, rel=1e-3)
    assert 'FAIL: static droop' in check.stdout and 'configured 0.04' in check.stdout
    assert 'not read by the governor' in check.stdout


PRODUCT = ROOT / 'test' / 'governors' / 'product_governor.py'
ALL = ('--products', 'fcr-n,fcr-d-up,fcr-d-down')


def _product(domain_id, namespace, *params):
    args = [a for p in params for a in ('-p', p)]
    return subprocess.Popen([sys.executable, str(PRODUCT), '--ros-args', *args,
                             '-r', f'__ns:=/{namespace}'], env=env_for(domain_id))


def test_check_governor_is_a_conformance_test_of_each_product():
    # Issue 24, item 7: a governor written from docs/governor.md (a droop per product with a
    # 1 s lag, configured from run/operating_point, with the tick echo and the performance
    # modes) checked on FCR-N and both FCR-D directions, each phase opened by its operating
    # point. Expected values: its static droops are the ones handed (0.04, 0.08), it has no
    # dead band and no FCR-D response inside 49.9 / 50.1 Hz (product_governor.py).
    d, ns = domain(57), 'p_plugin_products'
    governor = _product(d, ns, 'echo:=true', 'modes:=true')
    try:
        check, stats = _check(d, ns, *ALL, '--load', '0.7', '--droop', '0.04',
                              '--fcr-d-droop', '0.08', '--strict')
    finally:
        _stop(governor)
    assert check.returncode == 0, check.stdout + check.stderr
    assert 'governor conforms (fcr-n, fcr-d-up, fcr-d-down)' in check.stdout
    for key in ('setpoint_at_50_hz', 'fcr_d_up_setpoint_at_50_hz',
                'fcr_d_down_setpoint_at_50_hz'):
        assert float(stats[key]) == pytest.approx(0.7, abs=1e-9), key  # re-initialised
    assert float(stats['static_droop_gv']) == pytest.approx(0.04, rel=1e-4)
    assert float(stats['fcr_d_up_static_droop_gv']) == pytest.approx(0.08, rel=1e-4)
    assert float(stats['fcr_d_down_static_droop_gv']) == pytest.approx(0.08, rel=1e-4)
    # 0.2 Hz beyond the threshold: (0.2 / 50) / 0.08 = 0.05 pu
    assert float(stats['fcr_d_up_setpoint_at_49_7_hz']) == pytest.approx(0.75, abs=1e-6)
    assert float(stats['fcr_d_down_setpoint_at_50_3_hz']) == pytest.approx(0.65, abs=1e-6)
    assert float(stats['fcr_d_up_threshold_move_pu']) < 1e-12  # to rounding: none
    assert float(stats['fcr_n_dead_band_hz']) < 1e-5
    assert "tick_echo: each setpoint's own tick" in check.stdout
    # on below 49.7 Hz (0.1 Hz beyond the threshold, mode shifting on): the 49.7 Hz hold
    assert re.search(r'performance_mode_up: [1-9][0-9.]* s on', check.stdout), check.stdout
    # "in a few minutes": every product in under two and a half minutes of sim time
    assert float(stats['sim_time_s']) < 150
    assert int(stats['frequency_messages']) == int(stats['setpoints'])


def test_check_governor_names_a_dead_band_an_early_fcr_d_a_wrong_echo_and_a_wrong_start():
    # The same governor with five faults, each named (product_governor.py's parameters):
    # an 8 mHz FCR-N dead band (at 49.99 Hz 20 % of a proportional response), FCR-D acting
    # from 50 Hz (at 49.92 Hz 0.02 pu), the echo one tick ahead, performance mode up always
    # on (also where FCR-D is off), and its own Y0 0.6 kept where 0.7 is handed.
    d, ns = domain(58), 'p_plugin_faults'
    governor = _product(d, ns, 'echo:=true', 'modes:=true', 'dead_band_hz:=0.008',
                        'fcr_d_threshold_hz:=0.0', 'echo_offset:=1', 'modes_always:=true',
                        'own_load:=true')
    try:
        check, stats = _check(d, ns, '--products', 'fcr-n,fcr-d-up', '--load', '0.7',
                              '--strict')
    finally:
        _stop(governor)
    assert check.returncode == 1, check.stdout + check.stderr
    out = check.stdout
    assert float(stats['fcr_n_dead_band_hz']) == pytest.approx(0.008, abs=2e-4)
    assert 'FAIL: FCR-N dead band about 8.0 mHz' in out, out
    # 0.02 pu static, 99.3 % of it after 5 s of a 1 s lag: 0.0199
    assert 'FAIL: fcr-d-up: responded inside its threshold: the setpoint moved 0.0199' in out
    assert 'governor/tick: echo 1 for frequency message 0, which is tick 0 of its run' in out
    assert 'governor/performance_mode_up on at message 0 in the fcr-n phase' in out
    assert re.search(r'FAIL: fcr-n: did not start at the operating point handed on '
                     r'/p_plugin_faults/run/operating_point: setpoint 0\.6000 pu at message 0',
                     out), out


def _sine_run(d, ns, out):
    result = launch(make_request('fcr-n-sine:10', 0.75, 0.04), governor='external',
                    namespace=ns, domain_id=d, out=out, claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    _bag, recorded = signals_of(result.bag, ns)
    assert result.results['setpoints']['start']['within_limits'], result.results['notes']
    return result.results['sine'][0]['phase_deg'], recorded['gv_setpoint'][1]


def test_a_run_after_check_governor_equals_a_run_on_a_fresh_governor(tmp_path):
    # A slow governor (31 s, no proportional part) on a 10 s sine moves its setpoint by
    # 0.0026 pu, less than the servo's 0.0035 pu backlash: there the phase is sensitive to
    # any state the check leaves (before: 110.0 deg after the check, -32.1 deg fresh).
    # Parameters only: a governor that resets itself on run/operating_point would hide what
    # the check leaves.
    params = ('load:=0.75', 'droop:=0.04', 'gain:=0.0', 'feedback_time_s:=31.0',
              'operating_point_topic:=false')
    d, ns = domain(54), 'p_plugin_fresh'
    governor = _governor(d, ns, *params)
    try:
        fresh_phase, fresh_u = _sine_run(d, ns, tmp_path / 'fresh')
    finally:
        _stop(governor)
    d, ns = domain(55), 'p_plugin_checked'
    governor = _governor(d, ns, *params)
    try:
        check, stats = _check(d, ns)
        assert check.returncode == 0, check.stdout
        assert stats['restored'] == 'True'
        checked_phase, checked_u = _sine_run(d, ns, tmp_path / 'checked')
    finally:
        _stop(governor)
    diff = np.abs(checked_u - fresh_u)
    print(f'phase fresh {fresh_phase} deg, after the check {checked_phase} deg; setpoints '
          f'differ by at most {diff.max():.3g} pu (first {diff[0]:.3g} pu)')
    # Restored to 2e-4 of the 0.05 pu half-step (1e-5 pu): the run's setpoints are the fresh
    # run's to 2e-5 pu (before: 0.005 pu off at the start, which the start rule names now).
    # The phases are not compared since the plant starts at the operating point (issue 24)
    # rather than at the governor's first setpoint: inside the backlash, the restored
    # governor's 1e-5 pu offset from Y0 puts its 0.0026 pu movement against one edge of the
    # band and not the fresh one's (seen: -32.1 deg fresh, 147.9 deg after the check), a
    # property of a response smaller than the backlash, not of what the check leaves.
    assert diff.max() < 2e-5
    assert diff[0] < 2e-5


@pytest.mark.parametrize('args', [['--droop', 'nan'], ['--droop', '0'], ['--hold-max', 'nan'],
                                  ['--hold-max', '5']])
def test_check_governor_rejects_bad_options_before_touching_the_graph(args, capsys):
    assert main(['check-governor', *args]) == 2  # input error: nothing was run
    assert args[0] in capsys.readouterr().err


def test_setpoint_only_governor_takes_its_operating_point_from_the_graph(tmp_path):
    """No load or droop given to the governor: it reads ``run/operating_point``."""
    d, ns = domain(56), 'p_plugin_op'
    # Its own defaults are Y0 = 0.6 and 4 %; the run is at Y0 = 0.75 and 8 %. A fast lag
    # (T_feedback 0.1 s) so that the setpoint follows the static droop line closely.
    governor = _governor(d, ns, 'feedback_time_s:=0.1')
    try:
        result = launch(make_request('fcr-n-sine:10', 0.75, 0.08), governor='external',
                        namespace=ns, domain_id=d, out=tmp_path, claim_wait_s=claim_wait())
    finally:
        _stop(governor)
    assert result.returncode == 0, result.message
    _bag, recorded = signals_of(result.bag, ns)
    u = recorded['gv_setpoint'][1]
    assert len(u) == 20000
    # Steady state at 50 Hz on the first tick: Y0 = 0.75 exactly (the default would be 0.6).
    assert u[0] == pytest.approx(0.75, abs=1e-9)
    # Static response to +-0.1 Hz at 8 %: (0.1 / 50) / 0.08 = 0.025 pu either side (0.05 at
    # the default 4 %). The governor's gain at a 10 s period: |(K + 1 / (1 + j w tau))| /
    # (1 + K) with K = 0.25, tau = (1 + K) * 0.1 s, w = 2 pi / 10 s: 0.997.
    half = (u[-2000:].max() - u[-2000:].min()) / 2
    assert half == pytest.approx(0.997 * 0.025, rel=0.01)


def test_a_governor_ramping_in_over_5_s_is_settled_by_the_settle_phase_live_and_offline(
        tmp_path):
    # Issue 24, item 4: a governor that starts 0.05 pu below each operating point and ramps
    # in over 5 s (product_governor.py ramp_in_s). Without a settle phase its start is named
    # (not evaluable); with the 20 s phase prequal --governor gives every test, it is at the
    # operating point and the unit steady when the test signal starts: judged so, and
    # `score` of the bag says the same. (Seen: the unit steady from 8.2 s, the ramp-in, the
    # governor's 1 s lag and the runner's following; the GV 0.0035 pu below the setpoint,
    # the servo's backlash approached from below.)
    d = domain(59)  # a namespace per run (a launch's claim stays while its process lives)
    governors = [_product(d, ns, 'ramp_in_s:=5.0') for ns in ('p_ramp_plain', 'p_ramp_settled')]
    try:
        named = launch(make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=30),
                       governor='external', namespace='p_ramp_plain', domain_id=d,
                       out=tmp_path / 'plain', claim_wait_s=claim_wait())
        settled = launch(make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=30, settle_s=20),
                         governor='external', namespace='p_ramp_settled', domain_id=d,
                         out=tmp_path / 'settled', claim_wait_s=claim_wait())
    finally:
        for governor in governors:
            _stop(governor)
    assert named.returncode == 0 and settled.returncode == 0, (named.message, settled.message)
    assert named.results['evaluable'] is False
    assert 'product_governor did not start at the operating point: setpoint 0.7000 pu at ' \
        't = 0.00 s' in ' '.join(named.results['notes'])
    live = settled.results
    assert live['setpoints']['start']['within_limits'] is True, live['notes']
    assert live['settle']['steady'] is True and live['settle']['settle_s'] == 20.0
    assert 6.0 <= live['settle']['steady_from_s'] <= 12.0
    assert live['settle']['gv_pu'] == pytest.approx(0.75, abs=0.004)  # within the backlash
    assert 'settle' not in named.results
    out = tmp_path / 'score.json'
    assert main(['score', str(settled.bag), '--json', str(out)]) in (0, 3)
    (offline,) = json.loads(out.read_text())
    assert offline['settle'] == live['settle'] and offline['setpoints'] == live['setpoints']
    assert offline['evaluable'] == live['evaluable']
