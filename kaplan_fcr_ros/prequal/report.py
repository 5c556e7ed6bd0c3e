"""
The prequalification report: one self-contained HTML page (figures embedded as PNG data) with
the summary, a pass/fail table per test (value, limit, margin), and the figures; the PNGs are
also written beside it for pasting into other reports.
"""

import base64
import html
import re
from pathlib import Path

from ..kinds import kind_of
from ..procs import forked_map
from ..signals.editions import load_edition
from . import plots

REQUIREMENT_ORDER = ['1', '1b', '2', '3', 'drop-back', '4', '8', '9', '10', '12', '13']

CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;
max-width:1200px}
h1{font-size:22px}h2{font-size:18px;margin-top:32px;border-bottom:1px solid #ccc}
h3{font-size:15px;margin-bottom:4px}
table{border-collapse:collapse;margin:8px 0 16px 0;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}
td.l,th.l{text-align:left}.pass{background:#d9f2d9}.fail{background:#f8d0d0}
.na{color:#888}.meta{color:#555;font-size:13px}img{max-width:100%;border:1px solid #eee}
"""


def _fmt(x, digits=3):
    if x is None:
        return '&ndash;'
    if isinstance(x, (list, tuple)):
        return ' .. '.join(_fmt(v, digits) for v in x)
    if isinstance(x, bool):
        return 'yes' if x else 'no'
    if isinstance(x, (int, float)):
        return f'{x:.{digits}f}'
    return html.escape(str(x))


def _verdict(passed):
    if passed is None:
        return '<td class="na">&ndash;</td>'
    return '<td class="pass">pass</td>' if passed else '<td class="fail">FAIL</td>'


def _img(path):
    data = base64.b64encode(Path(path).read_bytes()).decode('ascii')
    return f'<img alt="{html.escape(Path(path).stem)}" src="data:image/png;base64,{data}">'


def _summary_table(summary):
    head = ''.join(f'<th>Req {r}</th>' for r in REQUIREMENT_ORDER)
    rows = []
    for s in summary.values():
        cells = ''.join(_verdict(s['requirements'].get(r)) for r in REQUIREMENT_ORDER)
        rows.append(
            f'<tr><td class="l">{s["product"]}</td>{cells}<td>{_fmt(s["k_red_ss"])}</td>'
            f'<td>{_fmt(s["k_red_dyn"])}</td>{_verdict(s["prequalified"])}'
            f'<td>{_fmt(s["prequalified_capacity_mw"], 2)}</td></tr>')
    return (f'<table><tr><th class="l">product</th>{head}<th>K_red,ss</th><th>K_red,dyn</th>'
            '<th>prequalified</th><th>capacity (MW)</th></tr>' + ''.join(rows) + '</table>')


def _points_table(summary):
    rows = []
    sources = any(p.get('capacity_source') for s in summary.values() for p in s['points'])
    for s in summary.values():
        for p in s['points']:
            op = p['operating_point']
            source = (f'<td class="l">{html.escape(p.get("capacity_source") or "")}</td>'
                      if sources else '')
            rows.append(f'<tr><td class="l">{s["product"]}</td><td class="l">{p["test"]}</td>'
                        f'<td>{_fmt(op.get("load_gv"), 2)}</td>'
                        f'<td>{_fmt(p["dP_theo_mw"], 2)}</td><td>{_fmt(p["k_red"])}</td>'
                        f'<td>{_fmt(p["capacity_mw"], 2)}</td>{source}</tr>')
    head = '<th class="l">dP_theo from</th>' if sources else ''
    return ('<table><tr><th class="l">product</th><th class="l">test</th><th>Y0</th>'
            '<th>dP_theo (MW)</th><th>K_red</th><th>capacity if prequalified (MW)</th>'
            + head + '</tr>' + ''.join(rows) + '</table>')


def _diagnosis(document):
    """Per product: each failure (test, direction, value, limit, margin), capacity, hints."""
    diagnosis = document.get('diagnosis') or {}
    parts = []
    for product, d in diagnosis.items():
        summary = document['summary'].get(product, {})
        if not d['failures'] and not d['not_evaluable'] and not d['hints']:
            continue
        parts.append(f'<h3>{html.escape(product)}</h3>')
        if d['failures']:
            rows = ''.join(
                f'<tr><td class="l">{html.escape(f["requirement"])}</td><td class="l">'
                f'{html.escape(str(f["id"]))} {html.escape(f["test"])}</td><td class="l">'
                f'{html.escape(f["direction"])}</td><td class="l">{html.escape(f["quantity"])}'
                f'</td><td>{_fmt(f["value"])}</td><td>{_fmt(f["limit"])}</td><td class="l">'
                f'{html.escape(f["unit"])}</td><td>{_pct(f["margin"])}</td><td class="l">'
                f'{html.escape(f["margin_basis"])}</td></tr>' for f in d['failures'])
            parts.append('<table><tr><th class="l">req</th><th class="l">test</th>'
                         '<th class="l">direction</th><th class="l">quantity</th><th>value</th>'
                         '<th>limit</th><th class="l">unit</th><th>margin</th>'
                         '<th class="l">margin of</th></tr>' + rows + '</table>')
        items = [f'<li>{html.escape(n["text"])}</li>' for n in d['not_evaluable']]
        if not summary.get('prequalified'):
            items.append(f'<li><b>Capacity:</b> {html.escape(d["capacity"]["text"])}</li>')
        items += [f'<li>{html.escape(h)}</li>' for h in d['hints']]
        if items:
            parts.append('<ul>' + ''.join(items) + '</ul>')
    return parts


def _pct(x):
    return '&ndash;' if x is None else f'{100 * x:+.1f} %'


def _test_table(test):
    rows = []
    for r in test['results']:
        note = html.escape(r.get('note', ''))
        rows.append(f'<tr><td class="l">{r["requirement"]}</td><td class="l">{r["quantity"]}'
                    f'</td><td>{_fmt(r["value"])}</td><td>{_fmt(r["limit"])}</td>'
                    f'<td class="l">{html.escape(r["unit"])}</td><td>{_fmt(r["margin"])}</td>'
                    f'{_verdict(r["passed"])}<td class="l">{note}</td></tr>')
    return ('<table><tr><th class="l">req</th><th class="l">quantity</th><th>value</th>'
            '<th>limit</th><th class="l">unit</th><th>margin</th><th>verdict</th>'
            '<th class="l">note</th></tr>' + ''.join(rows) + '</table>')


def _sine_table(test):
    rows = ''.join(f'<tr><td>{_fmt(r["period_s"], 0)}</td><td>{_fmt(r["amplitude_mw"])}</td>'
                   f'<td>{_fmt(r["phase_deg"], 1)}</td><td>{_fmt(r["gain_normalized"])}</td>'
                   f'<td>{_fmt(r["linearity"])}</td></tr>' for r in test.get('sine', []))
    return ('<table><tr><th>period (s)</th><th>amplitude (MW)</th><th>phase (deg)</th>'
            '<th>|F| normalised</th><th>linearity</th></tr>' + rows + '</table>')


def _draw(job):
    figure, args, path = job
    return str(plots.save(figure(*args), path))


def draw_figures(jobs, workers=2):
    """
    Draw and save ``jobs`` (``(figure_function, args, path)``), in forked worker processes
    when ``workers > 1`` and the platform forks (the data are shared, not copied; Ctrl-C lets
    the figures being drawn finish); returns the paths in the order of ``jobs``.
    """
    return list(forked_map(_draw, jobs, workers))


def write_report(document, scored, sine_groups, out, workers=2):
    """
    Write ``out/report.html`` and ``out/report/*.png``; returns the HTML path. ``workers``:
    processes drawing the figures (1: in this process).
    """
    out = Path(out)
    figures = out / 'report'
    figures.mkdir(parents=True, exist_ok=True)
    limits = load_edition(document['edition'])['limits']
    jobs, ids = [], []
    for entry, request, result, score in scored:
        if not score.evaluable:
            continue
        figure = kind_of(request.test).figure
        if figure is None:
            continue
        t, f, p = result
        name = re.sub(r'[^A-Za-z0-9.:-]+', '_', f'test_{entry["id"]}_{request.test.name}') + '.png'
        jobs.append((figure, (t, f, p, score), figures / name))
        ids.append(entry['id'])
    if sine_groups:
        jobs += [(plots.bode_figure, (sine_groups,), figures / 'bode.png'),
                 (plots.nyquist_figure, (sine_groups, limits['stability']),
                  figures / 'nyquist.png'),
                 (plots.disturbance_figure, (sine_groups, limits['performance']),
                  figures / 'disturbance.png')]
    paths = draw_figures(jobs, workers)
    images = dict(zip(ids, paths))
    sine_images = paths[len(ids):]
    unit = (document.get('unit') or {}).get('unit')
    settings = document['settings']
    title = html.escape(unit['name'] if unit else document['programme'])
    if document.get('kind') == 'campaign':
        meta = (f'<p class="meta">Field campaign <b>{html.escape(document["programme"])}</b>'
                + (f' (manifest {html.escape(document["manifest"])})'
                   if document.get('manifest') else '') +
                f', {len(document["tests"])} results, requirements edition '
                f'<b>{document["edition"]}</b>; '
                + (f'capacities not given are computed from unit file '
                   f'{html.escape(document["unit_source"])} ({unit["rated_power_mw"]:g} MW at '
                   f'{unit["head_m"]:g} m head). ' if unit else '') +
                f'T_FME = {settings["t_fme_s"]:g} s; P_ss over the last '
                f'{settings["steady_state_window_s"]:g} s of each hold. Scored in '
                f'{document["timing_s"]["total"]:.0f} s.</p>')
    else:
        meta = (f'<p class="meta">Programme <b>{html.escape(document["programme"])}</b>, '
                f'requirements edition <b>{document["edition"]}</b>, '
                f'{unit["rated_power_mw"]:g} MW at {unit["head_m"]:g} m head (unit file '
                f'{html.escape(document["unit_source"])}). T_FME = {settings["t_fme_s"]:g} s; '
                f'P_ss over the last {settings["steady_state_window_s"]:g} s of each hold. '
                f'Simulated in {document["timing_s"]["simulation"]:.0f} s, '
                f'{document["timing_s"]["total"]:.0f} s in all.</p>')
    parts = [
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>FCR prequalification: '
        f'{title}</title><style>{CSS}</style></head><body>',
        f'<h1>FCR prequalification report: {title}</h1>', meta,
        '<h2>Summary</h2>', _summary_table(document['summary']),
        '<h3>Capacity per tested operating point</h3>', _points_table(document['summary']),
    ]
    diagnosis = _diagnosis(document)
    if diagnosis:
        parts.append('<h2>Why it fails, and what would help</h2>')
        parts += diagnosis
    if sine_images:
        parts.append('<h2>Frequency response</h2>')
        parts += [_img(p) for p in sine_images]
    parts.append('<h2>Tests</h2>')
    for test in document['tests']:
        op = test['operating_point']
        status = ('not evaluable' if not test['evaluable'] else 'informational'
                  if test['passed'] is None else 'pass' if test['passed'] else 'FAIL')
        parts.append(f'<h3>Test {html.escape(test["id"])}: {html.escape(test["test"])} '
                     f'&mdash; {status}</h3>')
        parts.append(f'<p class="meta">Y0 = {_fmt(op.get("load_gv"), 2)}, FCR-N droop '
                     f'{_fmt(op.get("fcr_n_droop"), 4)}, FCR-D droop '
                     f'{_fmt(op.get("fcr_d_droop"), 4)}, dP_theo = '
                     f'{_fmt(test["capacity_mw"], 3)} MW'
                     + (f' ({html.escape(test["capacity_source"]["text"])})'
                        if test.get('capacity_source') else '') + '. '
                     + (f'File {html.escape(test["file"])}. ' if test.get('file') else '')
                     + (f'Files {html.escape(", ".join(test["files"]))}. '
                        if test.get('files') else '')
                     + html.escape(' '.join(test.get('notes', []))) + '</p>')
        if test.get('sine'):
            parts.append(_sine_table(test))
        parts.append(_test_table(test))
        if test['id'] in images and not test.get('sine'):
            parts.append(_img(images[test['id']]))
    parts.append('</body></html>')
    path = out / 'report.html'
    path.write_text('\n'.join(parts))
    return path
