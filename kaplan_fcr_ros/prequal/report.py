"""
The prequalification report: one self-contained HTML page (figures embedded as PNG data) with
the provenance (software and commit, run date, SHA-256 of every file read, simulation or field
measurement, assumptions), the completeness statement, the summary, a pass/fail table per test
(value, limit, margin in % of its basis), and the figures; the PNGs are also written beside it
for pasting into other reports, and the same content as ``report.pdf`` (:mod:`.pdf`) for
printing and filing.
"""

import base64
import functools
import html
import re
import sys
from pathlib import Path

from ..core.status import status_of
from ..procs import forked_map
from ..signals.editions import load_edition
from . import evidence, plots
from .evidence import REQUIREMENT_ORDER  # noqa: F401 (imported from here by study.compare)

CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;
max-width:1200px}
h1{font-size:22px}h2{font-size:18px;margin-top:32px;border-bottom:1px solid #ccc}
h3{font-size:15px;margin-bottom:4px}
table{border-collapse:collapse;margin:8px 0 16px 0;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}
td.l,th.l{text-align:left}.pass{background:#d9f2d9}.fail{background:#f8d0d0}
.warn{background:#fbe7b5}.borrowed{font-style:italic}.mono{font-family:monospace}
.na{color:#888}.meta{color:#555;font-size:13px}img{max-width:100%;border:1px solid #eee}
.box{border:2px solid #c98a00;background:#fff6dc;padding:8px 14px;margin:12px 0}
.box.ok{border-color:#5a9e5a;background:#eef8ee}.box.unknown{border-color:#aaa;
background:#f6f6f6}
@media print{body{margin:0;max-width:none}h2{break-after:avoid}img,table{break-inside:avoid}}
"""


#: The report's figure of one run, per test kind (a kind not here has none per run: sine sets
#: are drawn together as Bode, Nyquist and disturbance plots).
FIGURES = {'step': plots.step_figure, 'ramp': plots.ramp_figure}


def _fmt(x, digits=3):
    return html.escape(evidence.plain(x, digits))


def _cell(text, cls=''):
    return f'<td class="{cls}">{html.escape(text)}</td>' if cls else \
        f'<td>{html.escape(text)}</td>'


def _table(header, rows, left=()):
    """An HTML table: ``rows`` of ``[(text, css class)]``; columns ``left`` aligned left."""
    head = ''.join(f'<th class="l">{html.escape(h)}</th>' if i in left else
                   f'<th>{html.escape(h)}</th>' for i, h in enumerate(header))
    body = ''.join('<tr>' + ''.join(_cell(text, cls) for text, cls in row) + '</tr>'
                   for row in rows)
    return f'<table><tr>{head}</tr>{body}</table>'


def _img(path):
    data = base64.b64encode(Path(path).read_bytes()).decode('ascii')
    return f'<img alt="{html.escape(Path(path).stem)}" src="data:image/png;base64,{data}">'


def _provenance(document):
    """The Provenance section: a two-column table, then the input logs with their hashes."""
    rows = ''.join(f'<tr><th class="l">{html.escape(label)}</th><td class="l'
                   f'{" mono" if mono else ""}">{html.escape(text)}</td></tr>'
                   for label, text, mono in evidence.provenance_items(document))
    parts = ['<h2>Provenance</h2>', f'<table>{rows}</table>']
    inputs = evidence.input_rows(document)
    if inputs:
        parts.append(_table(['input log', 'kind', 'SHA-256'],
                            [[(p, 'l'), (k, 'l'), (h, 'l mono')] for p, k, h in inputs],
                            left=(0, 1, 2)))
    return parts


def _completeness(document):
    """The completeness statement: a warning box listing what is missing when incomplete."""
    c = evidence.completeness(document)
    if not c['known']:
        return ['<div class="box unknown">This results document does not say whether the '
                'programme is complete (written before completeness was recorded): check '
                'the tests below against the programme required.</div>']
    items = ''.join(f'<li>{html.escape(item)}</li>'
                    for item in evidence.completeness_items(document))
    head, cls = ('Complete', 'box ok') if c['complete'] else ('WARNING: INCOMPLETE', 'box')
    return [f'<div class="{cls}"><b>{head}.</b> {html.escape(c["text"])}'
            + (f'<ul>{items}</ul>' if items else '') + '</div>']


def _summary_table(document):
    table = _table(evidence.summary_header(), evidence.summary_rows(document), left=(0,))
    notes = ''.join(f'<li>{html.escape(n)}</li>' for n in evidence.borrowed_notes(document))
    return table + (f'<p class="meta">Borrowed verdicts:</p><ul class="meta">{notes}</ul>'
                    if notes else '')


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
            rows = [[(text, 'l' if i in (0, 1, 2, 3, 6, 8) else '') for i, text in
                     enumerate(cells)] for cells in evidence.failure_rows(d['failures'])]
            parts.append(_table(evidence.failure_header(), rows, left=(0, 1, 2, 3, 6, 8)))
        items = [f'<li>{html.escape(n["text"])}</li>' for n in d['not_evaluable']]
        if not summary.get('prequalified'):
            items.append(f'<li><b>Capacity:</b> {html.escape(d["capacity"]["text"])}</li>')
        items += [f'<li>{html.escape(h)}</li>' for h in d['hints']]
        if items:
            parts.append('<ul>' + ''.join(items) + '</ul>')
    return parts


def _test_table(document, test):
    left = (0, 1, 4, 6, 8)
    rows = [[(text, cls if i == 7 else 'l' if i in left else '') for i, text in
             enumerate(cells)] for cells, cls in evidence.test_rows(document, test)]
    return _table(evidence.test_header(), rows, left=left)


def _sine_table(test):
    return _table(evidence.sine_header(),
                  [[(text, '') for text in cells] for cells in evidence.sine_rows(test)])


def draw_one(job):
    """Draw and save one job of :func:`figure_jobs`; returns its path (text)."""
    figure, args, path = job
    return str(plots.save(figure(*args), path))


def draw_figures(jobs, workers=2):
    """
    Draw and save ``jobs`` (``(figure_function, args, path)``), in forked worker processes
    when ``workers > 1`` and the platform forks (the data are shared, not copied; Ctrl-C lets
    the figures being drawn finish); returns the paths in the order of ``jobs``.
    """
    return list(forked_map(draw_one, jobs, workers))


def figure_jobs(runs, sine_groups, out, edition):
    """
    The report's figures as jobs for :func:`draw_figures` (``(figure_function, args,
    path)``), in the order the report shows them: the Bode, Nyquist and disturbance figures
    of the sine sets, if any, then one per step and ramp test of ``runs`` (``(Recording,
    TestResult)`` pairs: a run's recording and its own score). Returns ``(jobs, ids)``:
    ``ids[i]`` is the test id of job ``i``, None for a sine-set figure. Makes ``out/report/``.
    """
    figures = Path(out) / 'report'
    figures.mkdir(parents=True, exist_ok=True)
    limits = load_edition(edition)['limits']
    jobs, ids = [], []
    if sine_groups:
        jobs += [(plots.bode_figure, (sine_groups,), figures / 'bode.png'),
                 (plots.nyquist_figure, (sine_groups, limits['stability']),
                  figures / 'nyquist.png'),
                 (plots.disturbance_figure, (sine_groups, limits['performance']),
                  figures / 'disturbance.png')]
        ids += [None] * len(jobs)
    for rec, score in runs:
        if not score.evaluable:
            continue
        figure = FIGURES.get(rec.metadata.get('kind'))
        if figure is None:
            continue
        t, f, p = rec.t, rec.signals['frequency'], rec.signals['power_mw']
        name = re.sub(r'[^A-Za-z0-9.:-]+', '_',
                      f'test_{rec.id}_{rec.metadata.get("test")}') + '.png'
        jobs.append((figure, (t, f, p, score), figures / name))
        ids.append(rec.id)
    return jobs, ids


class _Figures:
    """
    The figures of a report as they are drawn: ``drawn`` yields their paths in the order of
    the jobs; :meth:`wait` returns once a given one is on disk, so that the PDF is laid out
    while the later figures are still being drawn.
    """

    def __init__(self, jobs, drawn):
        self._pending = [str(path) for _f, _a, path in jobs]
        self._drawn = iter(drawn)
        self._done = set()

    def wait(self, path):
        path = str(path)
        while path not in self._done and self._pending:
            self._pending.pop(0)
            self._done.add(str(next(self._drawn)))

    def all(self):
        for path in list(self._pending):
            self.wait(path)


def write_report(document, runs, sine_groups, out, workers=2, drawn=None):
    """
    Write ``out/report.pdf`` (for printing and filing), ``out/report.html`` (the same
    content) and ``out/report/*.png`` for a results ``document``, the ``runs`` it was scored
    from (``(Recording, TestResult)`` pairs, for the figures of its steps and ramps) and its
    sine sets; returns the HTML path. ``workers``: processes drawing
    the figures (1: in this process). ``drawn``: an iterable of the paths of
    :func:`figure_jobs`' figures, in order, as something else draws them
    (``run_programme(report=True)`` draws them beside its bags); they are not drawn again,
    and the PDF is laid out while they come.
    """
    out = Path(out)
    jobs, ids = figure_jobs(runs, sine_groups, out, document['edition'])
    figures = _Figures(jobs, draw_figures(jobs, workers) if drawn is None else drawn)
    paths = [str(path) for _f, _a, path in jobs]
    images = {i: p for i, p in zip(ids, paths) if i is not None}
    sine_images = [p for i, p in zip(ids, paths) if i is None]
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
                + (f'Run on the node graph against '
                   f'{html.escape(evidence.describe_device(document["device_under_test"]))}, '
                   f'{document["timing_s"]["simulation"]:.0f} s of runs, '
                   if document.get('device_under_test') else
                   f'Simulated in {document["timing_s"]["simulation"]:.0f} s, ')
                + f'{document["timing_s"]["total"]:.0f} s in all.</p>')
    parts = [
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>FCR prequalification: '
        f'{title}</title><style>{CSS}</style></head><body>',
        f'<h1>FCR prequalification report: {title}</h1>', meta,
    ]
    parts += _completeness(document)
    parts += _provenance(document)
    parts += ['<h2>Summary</h2>', _summary_table(document),
              '<h3>Capacity per tested operating point</h3>', _points_table(document['summary'])]
    diagnosis = _diagnosis(document)
    if diagnosis:
        parts.append('<h2>Why it fails, and what would help</h2>')
        parts += diagnosis
    if sine_images:
        parts.append('<h2>Frequency response</h2>')
        parts += [functools.partial(_img, p) for p in sine_images]
    parts.append('<h2>Tests</h2>')
    for test in document['tests']:
        parts.append(f'<h3>Test {html.escape(test["id"])}: {html.escape(test["test"])} '
                     f'&mdash; {status_of(test)}</h3>')
        parts.append(f'<p class="meta">{html.escape(evidence.test_meta(test))}</p>')
        if test.get('sine'):
            parts.append(_sine_table(test))
        parts.append(_test_table(document, test))
        if test['id'] in images and not test.get('sine'):
            parts.append(functools.partial(_img, images[test['id']]))
    parts.append('</body></html>')
    pdf_error = None
    try:
        from .pdf import write_pdf
    except ImportError as exc:  # a venv made before fpdf2 was pinned: the HTML still stands
        pdf_error = exc
    else:
        write_pdf(document, out / 'report.pdf', title=f'FCR prequalification report: '
                  f'{unit["name"] if unit else document["programme"]}',
                  meta=html_to_text(meta), sine_images=sine_images, images=images,
                  wait=figures.wait)
    figures.all()
    path = out / 'report.html'
    path.write_text('\n'.join(part() if callable(part) else part for part in parts))
    if pdf_error is not None:
        print(f'report: {out / "report.pdf"} not written: {pdf_error} (install the pinned '
              'requirements: pip install -r requirements.txt)', file=sys.stderr)
    return path


def html_to_text(fragment):
    """The text of a small HTML fragment (tags dropped, entities decoded)."""
    return html.unescape(re.sub(r'<[^>]+>', '', fragment))
