"""
What ``identify`` writes: the fitted unit (``unit.yaml``, loadable by ``--unit`` from any
folder), ``identify.json`` and ``identify.html`` (measured against simulated power per test,
and the Bode plot of measured against simulated ``F(jw)`` for sine sets).
"""

import base64
import html
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import DT, __version__
from ..evaluation.sine import sine_period
from ..kinds import kind_of
from ..model.unit import UnitModel
from ..signals.sequences import sine_periods
from ..sim.spec import tested_capacity_mw

CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;
max-width:1200px}h1{font-size:22px}h2{font-size:18px;margin-top:28px;
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:8px 0 16px 0;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}
td.l,th.l{text-align:left}.yes{background:#d9f2d9}.no{background:#f3e3c0}
.meta{color:#555;font-size:13px}img{max-width:100%;border:1px solid #eee}
"""


DETERMINED_RULE = (
    'Residuals per signal (power, and GV and blade positions where logged) in units of the '
    "signal's noise (from the log's steady holds, else its second differences). The model "
    'explains the data when every signal of every log has an RMS residual within 1.3 times '
    'its noise, white residuals (Ljung-Box p >= 0.001 over 10 lags) and no 2 s stretch off by '
    'more than 4.5 standard errors; otherwise model_check names the tests and time ranges and '
    'no parameter is determined (ci is then the search range). ci is where the profile of the '
    'objective (the other parameters refitted) rises by less than 9 s^2 (3 sigma; s^2 the '
    "residual variance times (1 + rho)/(1 - rho) for the residuals' lag-1 autocorrelation), "
    'widened by half a sample for delays; ci_jacobian is fitted -/+ 3 std from the Jacobian. '
    'Determined when the model explains the data, the profile is bounded on both sides within '
    'the search range, its half-width is at most max(0.15 |value|, floor) (floor 0.0015 pu '
    'for pu keys, 0.02 s for s keys) and, for a rate limit, the motion reached it (peak speed '
    'at least 0.9 times the limit); reason says why not. A parameter not determined keeps its '
    'start value when ci holds it, else the fitted value.')


def fitted_unit(base, values):
    """The base unit with the fitted values, its characteristic as an absolute path."""
    unit = base.with_overrides(values)
    unit.data['unit']['characteristic'] = str(base.characteristic_path)
    return unit


def sine_responses(logs, simulated, model):
    """
    Per sine log: ``F`` of the measured and of the simulated power (same fit window, same
    normalisation by the fitted unit's ``dP_theo``; no FME correction: model against data).
    """
    out = []
    for log, power in zip(logs, simulated):
        if not kind_of(log.test).periodic:
            continue
        period = log.test.period_s
        table = {row['period_s']: row for row in sine_periods(log.edition)}
        stationary = table.get(period, {}).get('stationary', 5)
        length = log.t[-1] + (log.t[1] - log.t[0])
        start = max(0.0, length - stationary * period)
        capacity = tested_capacity_mw(model, log.test, log.op)
        tf, ff = log.frequency_raw
        f_at = np.interp(log.t, tf, ff)
        p_sim = np.interp(log.t, log.signal.t, power)
        try:
            measured = sine_period(log.t, f_at, log.power_mw, period, start, log.test.product,
                                   capacity)
            model_fit = sine_period(log.t, f_at, p_sim, period, start, log.test.product,
                                    capacity)
        except ValueError:
            continue
        out.append({'name': log.name, 'product': log.test.product, 'period_s': period,
                    'measured': {'gain_normalized': measured['gain_normalized'],
                                 'phase_deg': measured['phase_deg']},
                    'simulated': {'gain_normalized': model_fit['gain_normalized'],
                                  'phase_deg': model_fit['phase_deg']}})
    return out


def _png(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=90)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode('ascii')


def _power_figure(log, start, fitted):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(10, 4.6), sharex=True,
                                  gridspec_kw={'height_ratios': [3, 1]})
    ps = np.interp(log.t, log.signal.t, start)
    pf = np.interp(log.t, log.signal.t, fitted)
    ax.plot(log.t, log.power_mw, color='0.6', lw=0.8, label='measured')
    ax.plot(log.t, ps, color='tab:orange', lw=0.9, ls='--', label='start unit')
    ax.plot(log.t, pf, color='tab:blue', lw=1.0, label='fitted unit')
    ax.set_ylabel('power (MW)')
    test = 'replay (FCR-N)' if kind_of(log.test).from_file else log.test.name
    ax.set_title(f'{log.name}: {test}', fontsize=9)
    ax.legend(loc='best', fontsize=8)
    r = pf - log.power_mw
    axr.plot(log.t, r - r.mean(), color='tab:blue', lw=0.6)
    axr.set_ylabel('fitted - meas. (MW)')
    axr.set_xlabel('time (s)')
    fig.tight_layout()
    return _png(fig)


def _bode_figure(responses):
    return _png(bode_plot(responses))


def bode_plot(responses):
    """The Figure of measured against simulated gain and phase per tested period."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for product in sorted({r['product'] for r in responses}):
        rows = sorted((r for r in responses if r['product'] == product),
                      key=lambda r: r['period_s'])
        w = [2 * math.pi / r['period_s'] for r in rows]
        for which, style in (('measured', 'o'), ('simulated', 'x--')):
            am.semilogx(w, [r[which]['gain_normalized'] for r in rows], style,
                        label=f'{product} {which}')
            ap.semilogx(w, [r[which]['phase_deg'] for r in rows], style)
    am.set_ylabel('|F(jw)| (normalised gain, pu)')
    ap.set_ylabel('phase of F (deg)')
    ap.set_xlabel('angular frequency w (rad/s)')
    _plain_axes(am, ap, responses)
    am.legend(fontsize=8)
    am.grid(True, which='both', alpha=0.3)
    ap.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    return fig


#: Smallest span of the Bode axes: measured and simulated values that agree to 1e-5 would
#: otherwise get an axis of 1e-5 with matplotlib's offset notation (``1e-5+1.922e-1``).
MIN_GAIN_SPAN = 0.2  # of the mean gain
MIN_PHASE_SPAN_DEG = 10.0


def _widen(ax, low_span):
    low, high = ax.get_ylim()
    if high - low < low_span:
        middle = 0.5 * (low + high)
        ax.set_ylim(middle - 0.5 * low_span, middle + 0.5 * low_span)


def _plain_axes(am, ap, responses):
    """Plain tick labels (no offset notation), at least a readable span, w ticks as numbers."""
    from matplotlib.ticker import (FormatStrFormatter, LogLocator, NullFormatter,
                                   ScalarFormatter)
    gains = [r[k]['gain_normalized'] for r in responses for k in ('measured', 'simulated')]
    w = [2 * math.pi / r['period_s'] for r in responses]
    _widen(am, MIN_GAIN_SPAN * (abs(float(np.mean(gains))) or 1.0))
    _widen(ap, MIN_PHASE_SPAN_DEG)
    if max(w) / min(w) < 4:  # one or a few close periods: half a decade either side
        ap.set_xlim(min(w) / 2, max(w) * 2)
    for ax in (am, ap):
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        ax.yaxis.set_major_formatter(formatter)
    ap.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
    ap.xaxis.set_major_formatter(FormatStrFormatter('%g'))
    ap.xaxis.set_minor_formatter(NullFormatter())


def _parameter_rows(parameters):
    """The report's table rows of the fitted parameters: start, value, interval, unit,
    whether determined and why."""
    rows = []
    for key, p in parameters.items():
        det = 'yes' if p['determined'] else 'no'
        rows.append(f'<tr><td class="l">{html.escape(key)}</td><td>{_fmt(p["start"])}</td>'
                    f'<td>{_fmt(p["value"])}</td><td>{_fmt(p["ci"][0])} .. {_fmt(p["ci"][1])}'
                    f'</td><td>{html.escape(p["unit"])}</td><td class="{det}">{det}</td>'
                    f'<td class="l">{html.escape(p.get("reason") or "")}</td></tr>')
    return rows


def _fmt(x, digits=4):
    if x is None:
        return '&ndash;'
    if isinstance(x, float):
        return f'{x:.{digits}g}'
    return html.escape(str(x))


def write_outputs(out, base, logs, result, options=None):
    """Write ``unit.yaml``, ``identify.json`` and ``identify.html`` in ``out``; returns paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    unit = fitted_unit(base, result['values'])
    unit_path = out / 'unit.yaml'
    header = (f'# Fitted by kaplan-fcr identify {__version__} from {len(logs)} log(s), start '
              f'unit {base.source}.\n# Parameters the logs do not determine keep their start '
              'values (identify.json says which).\n')
    unit_path.write_text(header + unit.to_yaml())
    responses = sine_responses(logs, result['simulated'], UnitModel(unit))
    document = {
        'software': {'name': 'kaplan_fcr_ros', 'version': __version__},
        'start_unit': base.source,
        'fitted_unit': str(unit_path),
        'options': options or {},
        'determined_rule': DETERMINED_RULE,
        'model_check': result.get('model_check'),
        'parameters': result['parameters'],
        'tests': result['tests'],
        'sine_responses': responses,
        'fit': {'rounds': result['rounds'], 'simulate_calls': result['simulate_calls'],
                'lanes_simulated': result['lanes'], 'timing_s': result['timing_s'],
                'dt_s': DT},
    }
    json_path = out / 'identify.json'
    json_path.write_text(json.dumps(document, indent=1))
    rows = _parameter_rows(result['parameters'])
    tests = []
    for t in result['tests']:
        tests.append(f'<tr><td class="l">{html.escape(t["name"])}</td><td class="l">'
                     f'{html.escape(t["test"])}</td><td>{_fmt(t["rms_start_mw"])}</td>'
                     f'<td>{_fmt(t["rms_mw"])}</td><td>{_fmt(t["noise_mw"])}</td>'
                     f'<td>{_fmt(t["offset_mw"])}</td><td class="l">'
                     f'{html.escape(t["operating_point_source"])}</td></tr>')
    signals = []
    for t in result['tests']:
        for name, c in (t.get('check') or {}).items():
            ok = 'yes' if c['explained'] else 'no'
            ranges = ', '.join(f'{a:g}-{b:g} s' for a, b, _m in c['misfits'])
            signals.append(f'<tr><td class="l">{html.escape(t["name"])}</td><td class="l">'
                           f'{html.escape(name)}</td><td>{_fmt(c["rms"])}</td>'
                           f'<td>{_fmt(c["noise"])}</td><td>{c["ratio"]:.2f}</td>'
                           f'<td>{c["ljung_box_p"]:.2g}</td><td class="l">{ranges}</td>'
                           f'<td class="{ok}">{ok}</td></tr>')
    check = result.get('model_check') or {}
    verdict = (f'<h2>Does the model explain the data?</h2><p class="meta">'
               f'{html.escape(check.get("text", ""))}</p><table><tr><th class="l">log</th>'
               f'<th class="l">signal</th><th>rms residual</th><th>noise</th><th>ratio</th>'
               f'<th>Ljung-Box p</th><th class="l">misfits</th><th>explained</th></tr>'
               f'{"".join(signals)}</table>') if check else ''
    figures = [f'<h3>{html.escape(log.name)}</h3><img alt="power" src="data:image/png;base64,'
               f'{_power_figure(log, s, f)}">'
               for log, s, f in zip(logs, result['start_simulated'], result['simulated'])]
    bode = ''
    if responses:
        bode = (f'<h2>Sine tests: measured against simulated F(jw)</h2><img alt="bode" '
                f'src="data:image/png;base64,{_bode_figure(responses)}">')
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>identify</title>
<style>{CSS}</style></head><body><h1>Identified unit parameters</h1>
<p class="meta">Start unit {html.escape(base.source)}; fitted unit
{html.escape(str(unit_path))}; {result['simulate_calls']} simulations
({result['lanes']} lanes) in {result['timing_s']['total']:.0f} s.
{html.escape(document['determined_rule'])}</p>
<table><tr><th class="l">key</th><th>start</th><th>value</th><th>CI (3 sigma)</th><th>unit</th>
<th>determined</th><th class="l">why not</th></tr>{''.join(rows)}</table>
{verdict}
<h2>Fit error per test</h2><table><tr><th class="l">log</th><th class="l">test</th>
<th>rms, start (MW)</th><th>rms, fitted (MW)</th><th>noise (MW)</th><th>offset (MW)</th>
<th class="l">operating point from</th></tr>{''.join(tests)}</table>
{bode}<h2>Measured against simulated power</h2>{''.join(figures)}</body></html>
"""
    html_path = out / 'identify.html'
    html_path.write_text(page)
    return unit_path, json_path, html_path


REPORT_RULE = (
    'Each quantity of the report is weighted by its uncertainty (z = (simulated - measured) / '
    'uncertainty). The model reproduces the report when every |z| <= 3 and the chi-square has '
    'p >= 0.001; otherwise no parameter is determined and ci is the search range. ci is where '
    'the profile of the chi-square (the other parameters refitted) rises by less than 9; '
    'determined when the model reproduces the report and the profile is bounded within the '
    'search range and its half-width within max(0.15 |value|, floor).')


def write_report_outputs(out, base, result, options=None):
    """``identify --report``: ``unit.yaml``, ``identify.json``, ``identify.html``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    unit = fitted_unit(base, result['values'])
    unit_path = out / 'unit.yaml'
    unit_path.write_text(
        f'# Fitted by kaplan-fcr identify {__version__} to the test report '
        f'{(options or {}).get("report")}, start unit {base.source}.\n# Parameters the report '
        'does not determine keep their start values (identify.json says which).\n'
        + unit.to_yaml())
    document = {
        'software': {'name': 'kaplan_fcr_ros', 'version': __version__},
        'start_unit': base.source, 'fitted_unit': str(unit_path), 'options': options or {},
        'determined_rule': REPORT_RULE, 'model_check': result['model_check'],
        'parameters': result['parameters'], 'quantities': result['quantities'],
        'comparison': result.get('comparison'),
        'fit': {'rounds': result['rounds'], 'simulate_calls': result['simulate_calls'],
                'lanes_simulated': result['lanes'], 'timing_s': result['timing_s']},
    }
    json_path = out / 'identify.json'
    json_path.write_text(json.dumps(document, indent=1))
    rows = _parameter_rows(result['parameters'])
    quantities = []
    for q in result['quantities']:
        ok = 'yes' if q['within_uncertainty'] else 'no'
        where = q['quantity'] + ('' if q['period_s'] is None else f' at {q["period_s"]:g} s')
        quantities.append(f'<tr><td class="l">{html.escape(q["test"])} at Y0 '
                          f'{q["load_gv"]:g}</td><td class="l">{html.escape(where)}</td>'
                          f'<td>{_fmt(q["measured"])}</td><td>{_fmt(q["uncertainty"])}</td>'
                          f'<td>{_fmt(q["fitted"])}</td><td>{q["z_start"]:+.2f}</td>'
                          f'<td>{q["z"]:+.2f}</td><td class="{ok}">{ok}</td></tr>')
    comparison = ''
    if result.get('comparison'):
        from .compare import html_section
        comparison = html_section(result['comparison'], options.get('report'))
    page = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>identify</title>
<style>{CSS}</style></head><body><h1>Unit parameters fitted to a test report</h1>
<p class="meta">Report {html.escape(str((options or {}).get('report')))}; start unit
{html.escape(base.source)}; fitted unit {html.escape(str(unit_path))};
{result['simulate_calls']} simulations ({result['lanes']} lanes) in
{result['timing_s']['total']:.0f} s. {html.escape(REPORT_RULE)}</p>
<table><tr><th class="l">key</th><th>start</th><th>value</th><th>CI (3 sigma)</th><th>unit</th>
<th>determined</th><th class="l">why not</th></tr>{''.join(rows)}</table>
<h2>Does the model reproduce the report?</h2><p class="meta">
{html.escape(result['model_check']['text'])}</p>
<table><tr><th class="l">test</th><th class="l">quantity</th><th>measured</th>
<th>uncertainty</th><th>fitted</th><th>z, start</th><th>z, fitted</th><th>within</th></tr>
{''.join(quantities)}</table>{comparison}</body></html>
"""
    html_path = out / 'identify.html'
    html_path.write_text(page)
    return unit_path, json_path, html_path
