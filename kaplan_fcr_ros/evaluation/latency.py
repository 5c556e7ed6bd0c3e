"""
Latency gates: a measured delay of the loop (median, p99, max) against limits, one gate per
named record, in the run's result beside the real-time tick gate.

A record is what a measuring node wrote at the end of a run (``summarize`` of its samples, in
seconds; NaN samples are failed measurements, counted as ``failed``). The run's metadata
carries the records as ``meta['latency'] = {name: record}`` (``None``: expected, but none
arrived); :func:`check_latencies` judges each against ``EvaluationSettings.latency_limits
(name)`` and puts the figures in ``result.timing['latency'][name]``. A record above a limit,
or missing, makes the run not evaluable, naming the record, the figure and the limit.

Records today: ``plc_io``, the Modbus write+read round trip of the PLC bridge per tick
(:mod:`kaplan_fcr_ros.ros.modbus_bridge`), with the ticks the bridge skipped (it exchanges
for the newest tick only: a PLC slower than the tick rate is skipped over, never queued);
more than ``skipped_share`` of the run's ticks skipped makes the run not evaluable. Any other
measured delay (a governor's setpoint latency, say) gates the same way under its own name and
limits.
"""

from dataclasses import dataclass

import numpy as np

from .series import NotEvaluable

#: What each record measures, for messages.
DESCRIPTIONS = {'plc_io': 'PLC I/O round trip (Modbus write + read per tick)'}


@dataclass(frozen=True)
class LatencyLimits:
    """Largest median, 99th percentile and maximum (s), and number of failed samples."""

    median_s: float
    p99_s: float
    max_s: float
    failed: int = 0
    #: The largest share of the run's ticks the measuring node may skip (None: not gated).
    skipped_share: object = None


def summarize(samples_s):
    """Figures of latency samples (s): count, failed (NaN), median, p99, max, min, mean."""
    x = np.asarray(samples_s, dtype=float)
    ok = x[np.isfinite(x)]
    out = {'count': int(len(x)), 'failed': int(len(x) - len(ok))}
    if len(ok):
        out.update(median_s=float(np.median(ok)), p99_s=float(np.percentile(ok, 99)),
                   max_s=float(ok.max()), min_s=float(ok.min()), mean_s=float(ok.mean()))
    return out


def gate(name, record, limits):
    """``(figures, reason)``: the record's figures with its limits and ``within_limits``;
    ``reason`` None when it is within them, else the sentence saying why not."""
    what = DESCRIPTIONS.get(name, name)
    figures = {'max_median_s': limits.median_s, 'max_p99_s': limits.p99_s,
               'max_max_s': limits.max_s, 'max_failed': limits.failed}
    if not isinstance(record, dict) or not record.get('count'):
        figures['within_limits'] = False
        return figures, f'{what}: no measurement recorded ({name}), cannot tell the delay'
    for key in ('count', 'failed', 'median_s', 'p99_s', 'max_s'):
        if record.get(key) is not None:
            figures[key] = record[key]
    broken = []
    for key, limit, label in (('median_s', limits.median_s, 'median'),
                              ('p99_s', limits.p99_s, 'p99'), ('max_s', limits.max_s, 'max')):
        value = record.get(key)
        if value is None or not value <= limit:
            shown = 'none' if value is None else f'{value * 1000:.2f} ms'
            broken.append(f'{label} {shown} (at most {limit * 1000:g} ms allowed)')
    failed = int(record.get('failed') or 0)
    if failed > limits.failed:
        broken.append(f'{failed} of {record["count"]} ticks without an answer (at most '
                      f'{limits.failed} allowed)')
    if limits.skipped_share is not None and record.get('skipped') is not None:
        skipped = int(record['skipped'])
        ticks = int(record.get('ticks') or record['count'] + skipped)
        share = skipped / ticks if ticks else 0.0
        figures.update(skipped=skipped, ticks=ticks, max_skipped_share=limits.skipped_share)
        if share > limits.skipped_share:
            broken.append(f'{skipped} of {ticks} ticks skipped ({share:.1%}; at most '
                          f'{limits.skipped_share:.0%} allowed): an exchange took longer than '
                          'a tick that often, so the PLC worked on fewer frequency samples '
                          'than the test signal has')
    figures['within_limits'] = not broken
    if not broken:
        return figures, None
    return figures, f'{what} too slow: ' + ', '.join(broken)


def check_latencies(result, meta, settings, partial=False, _signals=None):
    """Gate every latency record in ``meta['latency']`` (see the module docstring)."""
    records = meta.get('latency')
    if not isinstance(records, dict) or not records or partial:
        return
    reasons = []
    gated = result.timing.setdefault('latency', {})
    for name in sorted(records):
        figures, reason = gate(name, records[name], settings.latency_limits(name))
        gated[name] = figures
        if reason:
            reasons.append(reason)
    if reasons:
        raise NotEvaluable('; '.join(reasons))
