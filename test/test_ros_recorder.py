"""
The recorder never loses or misaligns samples silently (the recorder brief), on the real graph.

Domain ids: offsets 65-67 of test_ros_graph's scheme (KFR_TEST_DOMAIN_BASE); namespaces k_rec*.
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
from test_ros_graph import domain  # noqa: E402

TICKS = 20000  # fcr-n-sine:10: 20 periods of 10 s at 100 Hz
NS = 10_000_000


@pytest.fixture(scope='module')
def sine_request():
    return make_request('fcr-n-sine:10', 0.75, 0.04)


def with_drops(monkeypatch, drops):
    """Give every node of the launched graph ``drop_samples`` (only the recorder reads it)."""
    original = launcher._parameters

    def parameters(*args, **kwargs):
        return dict(original(*args, **kwargs), drop_samples=list(drops))
    monkeypatch.setattr(launcher, '_parameters', parameters)


@pytest.mark.parametrize('layout,offset', [('single', 65), ('multi', 66)])
def test_lost_samples_make_the_launch_incomplete(tmp_path, monkeypatch, sine_request, layout,
                                                 offset):
    """
    Symptom: 19 991 of 20 000 frequency samples recorded and the run scored as clean. Here the
    recorder loses samples 10 000-10 008 of fcr/frequency (9, the issue's count): they stay
    gaps at ticks 10 000-10 008 in the bag (the later samples keep their own ticks), the
    recorder reports 19 991 of 20 000, the launch is not complete (the CLI's exit code 3) and
    scoring the bag notes the gap at t = 100.00-100.08 s and is not evaluable.
    """
    ns = f'k_rec_{layout}'
    with_drops(monkeypatch, ['fcr/frequency:10000:9'])
    result = launcher.launch(sine_request, layout=layout, namespace=ns,
                             domain_id=domain(offset), out=tmp_path, progress=False)
    assert result.returncode == 0, result.message
    assert result.status['state'] == 'done' and result.status['ticks'] == TICKS
    report = result.metadata['recorder']
    freq = report['topics'][f'/{ns}/fcr/frequency']
    assert freq == {'recorded': TICKS - 9, 'expected': TICKS, 'missing': 9,
                    'gaps': [[10000, 9]]}
    assert report['complete'] is False
    assert report['topics'][f'/{ns}/plant/power']['missing'] == 0
    assert result.complete is False and not launch_complete(result)
    assert f'/{ns}/fcr/frequency: 19991 of 20000 ticks recorded, 9 lost at ticks ' \
           '10000-10008 (t = 100.00-100.08 s)' in result.message
    # the bag: stamps from the sequence numbers, not the count
    stamps, _ = read_bag(result.bag).topics[f'/{ns}/fcr/frequency']
    expected = np.delete(np.arange(TICKS), np.arange(10000, 10009)) * NS
    np.testing.assert_array_equal(stamps, expected)
    t, signals, _meta, notes = load_bag(result.bag)
    assert len(t) == TICKS and np.count_nonzero(np.isnan(signals['frequency'])) == 9
    assert any(n.startswith('fcr/frequency: 9 ticks missing (t = 100.00-100.08 s)')
               for n in notes), notes
    # the recorder's error is in its log too (multi: its own process log)
    if layout == 'multi':
        log = (Path(str(result.bag) + '_logs') / 'mcap_recorder.log').read_text()
        assert '19991 of 20000 ticks recorded' in log


def test_clean_run_reports_complete(tmp_path, sine_request):
    """Control: nothing dropped, the report says complete and the launch is complete."""
    ns = 'k_rec_clean'
    result = launcher.launch(sine_request, namespace=ns, domain_id=domain(67), out=tmp_path,
                             progress=False)
    assert result.returncode == 0, result.message
    report = result.metadata['recorder']
    assert report['complete'] is True and report['error'] is None
    assert all(v['recorded'] == TICKS and v['gaps'] == [] for v in report['topics'].values())
    assert result.complete is True
