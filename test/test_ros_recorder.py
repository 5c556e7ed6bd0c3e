"""
The recorder never loses or misaligns samples silently (the recorder brief), on the real graph.

Domain ids: offsets 65-67 of test_ros_graph's scheme (KFR_TEST_DOMAIN_BASE); namespaces k_rec*.
The run is a 30 s replay (3 001 ticks): what is checked here (the recorder's counts, gaps,
stamps and the launcher's verdict) does not depend on the test signal or its length, and the
graph steps about 400 ticks/s, so the 20 000 ticks of the issue's fcr-n-sine:10 cost 50 s a
launch where this costs 8.
Samples are discarded inside the recorder by its test-only ``drop_samples`` parameter (as if
DDS had lost them on the way); everything after that is the production path: the stamp from
the publication sequence number, the end-of-run count check, the ``recorder/report`` record,
the launcher's verdict and ``load_bag``.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.cli import launch_complete
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.ros import launcher
from kaplan_fcr_ros.sim import make_request

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import claim_wait  # noqa: E402
from test_ros_graph import domain  # noqa: E402

TICKS = 3001  # the replay below: t = 0 to 30.00 s at 100 Hz
NS = 10_000_000


@pytest.fixture(scope='module')
def replay_request(tmp_path_factory):
    """A 30 s replay of a 50 Hz +- 50 mHz sine (a time_s,frequency_hz CSV at 10 Hz)."""
    csv = tmp_path_factory.mktemp('replay') / 'freq.csv'
    t = np.arange(301) * 0.1
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.75, 0.04)
    assert len(request.signal.t) == TICKS
    return request


def with_drops(monkeypatch, drops):
    """Give every node of the launched graph ``drop_samples`` (only the recorder reads it)."""
    original = launcher._parameters

    def parameters(*args, **kwargs):
        return dict(original(*args, **kwargs), drop_samples=list(drops))
    monkeypatch.setattr(launcher, '_parameters', parameters)


@pytest.mark.parametrize('layout,offset', [('single', 65), ('multi', 66)])
def test_lost_samples_make_the_launch_incomplete(tmp_path, monkeypatch, replay_request, layout,
                                                 offset):
    """
    Symptom: 19 991 of 20 000 frequency samples recorded and the run scored as clean. Here the
    recorder loses samples 1 000-1 008 of fcr/frequency (9, the issue's count): they stay
    gaps at ticks 1 000-1 008 in the bag (the later samples keep their own ticks), the
    recorder reports 2 992 of 3 001, the launch is not complete (the CLI's exit code 3) and
    loading the bag notes the gap at t = 10.00-10.08 s.
    """
    ns = f'k_rec_{layout}'
    with_drops(monkeypatch, ['fcr/frequency:1000:9'])
    result = launcher.launch(replay_request, layout=layout, namespace=ns,
                             domain_id=domain(offset), out=tmp_path, progress=False,
                             claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    assert result.status['state'] == 'done' and result.status['ticks'] == TICKS
    report = result.metadata['recorder']
    freq = report['topics'][f'/{ns}/fcr/frequency']
    assert freq == {'recorded': TICKS - 9, 'expected': TICKS, 'missing': 9,
                    'gaps': [[1000, 9]]}
    assert report['complete'] is False
    assert report['topics'][f'/{ns}/plant/power']['missing'] == 0
    assert result.complete is False and not launch_complete(result)
    assert f'/{ns}/fcr/frequency: 2992 of 3001 ticks recorded, 9 lost at ticks ' \
           '1000-1008 (t = 10.00-10.08 s)' in result.message
    # the bag: stamps from the sequence numbers, not the count
    stamps, _ = read_bag(result.bag).topics[f'/{ns}/fcr/frequency']
    expected = np.delete(np.arange(TICKS), np.arange(1000, 1009)) * NS
    np.testing.assert_array_equal(stamps, expected)
    t, signals, _meta, notes = load_bag(result.bag)
    assert len(t) == TICKS and np.count_nonzero(np.isnan(signals['frequency'])) == 9
    assert any(n.startswith('fcr/frequency: 9 ticks missing (t = 10.00-10.08 s)')
               for n in notes), notes
    # the recorder's error is in its log too (multi: its own process log)
    if layout == 'multi':
        log = (Path(str(result.bag) + '_logs') / 'mcap_recorder.log').read_text()
        assert '2992 of 3001 ticks recorded' in log


def test_clean_run_reports_complete(tmp_path, replay_request):
    """Control: nothing dropped, the report says complete and the launch is complete."""
    ns = 'k_rec_clean'
    result = launcher.launch(replay_request, namespace=ns, domain_id=domain(67), out=tmp_path,
                             progress=False, claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    report = result.metadata['recorder']
    assert report['complete'] is True and report['error'] is None
    assert all(v['recorded'] == TICKS and v['gaps'] == [] for v in report['topics'].values())
    assert result.complete is True
