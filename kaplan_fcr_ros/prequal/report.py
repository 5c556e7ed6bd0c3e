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

from markupsafe import Markup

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


def _h(template, *values, **named):
    """
    HTML of ``template`` (markup we wrote) with every value escaped: the one way a value
    enters the page. A value that is already :class:`~markupsafe.Markup` (HTML made by this
    function or :func:`_join`) is kept as it is; anything else (a unit name, a programme, an
    edition's path, a manifest, a file name, a note) is escaped, whatever it holds.
    """
    return Markup(template).format(*values, **named)


def _join(parts, sep=''):
    """Parts joined into HTML, each one escaped unless it is Markup already."""
    return Markup(sep).join(parts)


def _fmt(x, digits=3):
    return evidence.plain(x, digits)


def _cell(text, cls=''):
    return _h('<td class="{}">{}</td>', cls, text) if cls else _h('<td>{}</td>', text)


def _table(header, rows, left=()):
    """An HTML table: ``rows`` of ``[(text, css class)]``; columns ``left`` aligned left."""
    head = _join(_h('<th class="l">{}</th>', h) if i in left else _h('<th>{}</th>', h)
                 for i, h in enumerate(header))
    body = _join(_h('<tr>{}</tr>', _join(_cell(text, cls) for text, cls in row))
                 for row in rows)
    return _h('<table><tr>{}</tr>{}</table>', head, body)


def _img(path):
    data = base64.b64encode(Path(path).read_bytes()).decode('ascii')
    return _h('<img alt="{}" src="data:image/png;base64,{}">', Path(path).stem, data)


def _provenance(document):
    """The Provenance section: a two-column table, then the input logs with their hashes."""
    rows = _join(_h('<tr><th class="l">{}</th><td class="{}">{}</td></tr>', label,
                    'l mono' if mono else 'l', text)
                 for label, text, mono in evidence.provenance_items(document))
    parts = [Markup('<h2>Provenance</h2>'), _h('<table>{}</table>', rows)]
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
        return [Markup('<div class="box unknown">This results document does not say whether '
                       'the programme is complete (written before completeness was '
                       'recorded): check the tests below against the programme required.'
                       '</div>')]
    items = _join(_h('<li>{}</li>', item) for item in evidence.completeness_items(document))
    head, cls = ('Complete', 'box ok') if c['complete'] else ('WARNING: INCOMPLETE', 'box')
    return [_h('<div class="{}"><b>{}.</b> {}{}</div>', cls, head, c['text'],
               _h('<ul>{}</ul>', items) if items else '')]


def _summary_table(document):
    table = _table(evidence.summary_header(), evidence.summary_rows(document), left=(0,))
    reduced = _join(_h('<li>{}</li>', n) for n in evidence.reduced_notes(document))
    notes = _join(_h('<li>{}</li>', n) for n in evidence.borrowed_notes(document))
    return table + (_h('<p class="meta">Reduced by K_red:</p><ul class="meta">{}</ul>',
                       reduced) if reduced else '') + \
        (_h('<p class="meta">Borrowed verdicts:</p><ul class="meta">{}</ul>', notes)
         if notes else '')


def _points_table(summary):
    rows = []
    sources = any(p.get('capacity_source') for s in summary.values() for p in s['points'])
    for s in summary.values():
        for p in s['points']:
            op = p['operating_point']
            source = (_h('<td class="l">{}</td>', p.get('capacity_source') or '')
                      if sources else '')
            rows.append(_h('<tr><td class="l">{}</td><td class="l">{}</td><td>{}</td>'
                           '<td>{}</td><td>{}</td><td>{}</td>{}</tr>', s['product'], p['test'],
                           _fmt(op.get('load_gv'), 2), _fmt(p['dP_theo_mw'], 2),
                           _fmt(p['k_red']), _fmt(p['capacity_mw'], 2), source))
    head = Markup('<th class="l">dP_theo from</th>') if sources else ''
    return _h('<table><tr><th class="l">product</th><th class="l">test</th><th>Y0</th>'
              '<th>dP_theo (MW)</th><th>K_red</th><th>capacity if prequalified (MW)</th>'
              '{}</tr>{}</table>', head, _join(rows))


def _diagnosis(document):
    """Per product: each failure (test, direction, value, limit, margin), capacity, hints."""
    diagnosis = document.get('diagnosis') or {}
    parts = []
    for product, d in diagnosis.items():
        summary = document['summary'].get(product, {})
        if not d['failures'] and not d['not_evaluable'] and not d['hints']:
            continue
        parts.append(_h('<h3>{}</h3>', product))
        if d['failures']:
            rows = [[(text, 'l' if i in (0, 1, 2, 3, 6, 8) else '') for i, text in
                     enumerate(cells)] for cells in evidence.failure_rows(d['failures'])]
            parts.append(_table(evidence.failure_header(), rows, left=(0, 1, 2, 3, 6, 8)))
        items = [_h('<li>{}</li>', n['text']) for n in d['not_evaluable']]
        if not summary.get('prequalified'):
            items.append(_h('<li><b>Capacity:</b> {}</li>', d['capacity']['text']))
        items += [_h('<li>{}</li>', hint) for hint in d['hints']]
        if items:
            parts.append(_h('<ul>{}</ul>', _join(items)))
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
    name = unit['name'] if unit else document['programme']
    timing = document['timing_s']
    hold = _h('T_FME = {:g} s; P_ss over the last {:g} s of each hold. ', settings['t_fme_s'],
              settings['steady_state_window_s'])
    if document.get('kind') == 'campaign':
        recorded = document.get('recorded_unit') or {}
        field = document.get('field_data', True)  # a document of before: field logs
        meta = _h('<p class="meta">{} <b>{}</b>{}{}, {} results, requirements '
                  'edition <b>{}</b>; {}{}Scored in {:.0f} s.</p>',
                  'Field campaign' if field else 'Campaign of recorded runs',
                  document['programme'],
                  _h(' (manifest {})', document['manifest']) if document.get('manifest')
                  else '',
                  _h(' of unit <b>{}</b> (as its recordings say)', recorded['name'])
                  if recorded.get('name') and not unit else '',
                  len(document['tests']), document['edition'],
                  _h('capacities not given are computed from unit file {} ({:g} MW at {:g} m '
                     'head). ', document['unit_source'], unit['rated_power_mw'],
                     unit['head_m']) if unit else '', hold, timing['total'])
    else:
        device = document.get('device_under_test')
        ran = (_h('Run on the node graph against {}, {:.0f} s of runs, ',
                  evidence.describe_device(device), timing['simulation']) if device else
               _h('Simulated in {:.0f} s, ', timing['simulation']))
        meta = _h('<p class="meta">Programme <b>{}</b>, requirements edition <b>{}</b>, {:g} MW '
                  'at {:g} m head (unit file {}). {}{}{:.0f} s in all.</p>',
                  document['programme'], document['edition'], unit['rated_power_mw'],
                  unit['head_m'], document['unit_source'], hold, ran, timing['total'])
    parts = [
        _h('<!DOCTYPE html><html><head><meta charset="utf-8"><title>FCR prequalification: '
           '{}</title><style>{}</style></head><body>', name, Markup(CSS)),
        _h('<h1>FCR prequalification report: {}</h1>', name), meta,
    ]
    parts += _completeness(document)
    parts += _provenance(document)
    parts += [Markup('<h2>Summary</h2>'), _summary_table(document),
              Markup('<h3>Capacity per tested operating point</h3>'),
              _points_table(document['summary'])]
    diagnosis = _diagnosis(document)
    if diagnosis:
        parts.append(Markup('<h2>Why it fails, and what would help</h2>'))
        parts += diagnosis
    if sine_images:
        parts.append(Markup('<h2>Frequency response</h2>'))
        parts += [functools.partial(_img, p) for p in sine_images]
    parts.append(Markup('<h2>Tests</h2>'))
    for test in document['tests']:
        parts.append(_h('<h3>Test {}: {} &mdash; {}</h3>', test['id'], test['test'],
                        status_of(test)))
        parts.append(_h('<p class="meta">{}</p>', evidence.test_meta(test)))
        if test.get('sine'):
            parts.append(_sine_table(test))
        parts.append(_test_table(document, test))
        if test['id'] in images and not test.get('sine'):
            parts.append(functools.partial(_img, images[test['id']]))
    parts.append(Markup('</body></html>'))
    pdf_error = None
    try:
        from .pdf import write_pdf
    except ImportError as exc:  # a venv made before fpdf2 was pinned: the HTML still stands
        pdf_error = exc
    else:
        write_pdf(document, out / 'report.pdf', title=f'FCR prequalification report: {name}',
                  meta=html_to_text(meta), sine_images=sine_images, images=images,
                  wait=figures.wait)
    figures.all()
    path = out / 'report.html'
    path.write_text(_join((part() if callable(part) else part for part in parts), '\n'))
    if pdf_error is not None:
        print(f'report: {out / "report.pdf"} not written: {pdf_error} (install the pinned '
              'requirements: pip install -r requirements.txt)', file=sys.stderr)
    return path


def html_to_text(fragment):
    """The text of a small HTML fragment (tags dropped, entities decoded)."""
    return html.unescape(re.sub(r'<[^>]+>', '', fragment))
