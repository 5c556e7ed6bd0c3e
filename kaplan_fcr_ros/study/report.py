"""
The study report: the analyses of a study table written beside it and drawn in one
self-contained HTML page (``report.html``, figures embedded as PNG data).

For a grid: heat maps of every margin over the two grid axes with the pass border (margin 0)
and the passing sets marked (``maps/*.png``). For a sample: standardized regression
coefficients with R^2 per output (``sensitivity.csv``: ``output, parameter, src, r2``), and
the pass probability of each requirement, of each product and of all together with a 95 %
Wilson interval (``pass_probability.csv``).
"""

import html
import math
from pathlib import Path

from .. import safe_yaml
from ..prequal.report import _img
from . import analysis

CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;
max-width:1200px}
h1{font-size:22px}h2{font-size:18px;margin-top:32px;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:8px 0 16px 0;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}
td.l,th.l{text-align:left}.pass{background:#d9f2d9}.fail{background:#f8d0d0}
.meta{color:#555;font-size:13px}img{max-width:100%;border:1px solid #eee}
.maps img{max-width:48%;margin:4px}
"""


def _num(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return '&ndash;'
    return f'{x:.{digits}f}'


def _spec(out_dir):
    path = Path(out_dir) / 'spec.yaml'
    if not path.exists():
        return {}
    data = safe_yaml.load(path, 'study spec')
    return data if isinstance(data, dict) else {}


def study_kind(rows, spec=None):
    """``'grid'`` or ``'sample'``: from the spec when it says, else from the table's shape."""
    spec = spec or {}
    if 'grid' in spec:
        return 'grid'
    if 'sample' in spec:
        return 'sample'
    return 'grid' if len(analysis.grid_axes(rows)) >= 2 else 'sample'


def analyse(out_dir, rows=None, spec=None):
    """
    Write the analyses of the study in ``out_dir`` beside its table; returns what was made:
    ``{'kind', 'rows', 'maps', 'sensitivity', 'pass_probability', 'files'}``.

    ``rows`` default to ``out_dir/table.csv``, ``spec`` to ``out_dir/spec.yaml`` if present.
    """
    out_dir = Path(out_dir)
    rows = analysis.read_table(out_dir / 'table.csv') if rows is None else rows
    spec = _spec(out_dir) if spec is None else spec
    kind = study_kind(rows, spec)
    made = {'kind': kind, 'rows': rows, 'maps': [], 'sensitivity': [], 'pass_probability': [],
            'files': []}
    if kind == 'grid':
        made['maps'] = analysis.grid_maps(rows, out_dir / 'maps')
        made['files'] += [p for _, p in made['maps']]
        return made
    records = analysis.sensitivity(rows)
    made['sensitivity'] = records
    made['files'].append(analysis.write_csv(out_dir / 'sensitivity.csv', records,
                                            ['output', 'parameter', 'src', 'r2', 'n']))
    margins = [r for r in records if r['output'].endswith('.margin') or
               r['output'] == analysis.MIN_MARGIN]
    figure = analysis.sensitivity_map(margins or records, out_dir / 'sensitivity.png')
    if figure:
        made['files'].append(figure)
    made['pass_probability'] = analysis.pass_probability(rows)
    if made['pass_probability']:
        made['files'].append(analysis.write_csv(
            out_dir / 'pass_probability.csv', made['pass_probability'],
            ['what', 'passed', 'n', 'probability', 'low', 'high']))
    return made


def _sensitivity_table(records, top=3):
    by_output = {}
    for r in records:
        by_output.setdefault(r['output'], []).append(r)
    lines = ['<table><tr><th class="l">output</th><th>R&sup2;</th><th>n</th>'
             f'<th class="l">largest |SRC| (top {top})</th></tr>']
    for output, items in by_output.items():
        ranked = sorted((r for r in items if not math.isnan(r['src'])),
                        key=lambda r: -abs(r['src']))[:top]
        text = ', '.join(f'{html.escape(r["parameter"])} {r["src"]:+.2f}' for r in ranked)
        lines.append(f'<tr><td class="l">{html.escape(output)}</td><td>{_num(items[0]["r2"], 2)}'
                     f'</td><td>{items[0]["n"]}</td><td class="l">{text}</td></tr>')
    lines.append('</table>')
    return '\n'.join(lines)


def _probability_table(records):
    lines = ['<table><tr><th class="l">requirement / product</th><th>passed</th><th>sets</th>'
             '<th>probability</th><th>95 % interval</th></tr>']
    for r in records:
        cls = ' class="pass"' if r['low'] >= 0.5 else (' class="fail"' if r['high'] < 0.5
                                                         else '')
        lines.append(f'<tr{cls}><td class="l">{html.escape(r["what"])}</td><td>{r["passed"]}'
                     f'</td><td>{r["n"]}</td><td>{_num(r["probability"])}</td>'
                     f'<td>{_num(r["low"])} .. {_num(r["high"])}</td></tr>')
    lines.append('</table>')
    return '\n'.join(lines)


def _grid_summary(rows):
    rows = analysis.with_summary_columns(rows)
    passing = [r for r in rows if r[analysis.ALL_PASSED]]
    finite = [r for r in rows if not math.isnan(r[analysis.MIN_MARGIN])]
    kinds = analysis.classify(rows)
    text = f'<p>{len(passing)} of {len(rows)} sets pass every requirement.'
    if finite:
        best = max(finite, key=lambda r: r[analysis.MIN_MARGIN])
        where = ', '.join(f'{html.escape(p)} = {best[p]:g}' for p in kinds['parameters']
                          if analysis._is_number(best.get(p)))
        text += (f' The largest smallest margin, {best[analysis.MIN_MARGIN]:.3f}, is at '
                 f'{where}.')
    return text + '</p>'


def write_study_report(out_dir, rows=None, spec=None, title=None):
    """Analyse the study in ``out_dir`` (see :func:`analyse`) and write ``report.html``."""
    out_dir = Path(out_dir)
    made = analyse(out_dir, rows, spec)
    rows = made['rows']
    kinds = analysis.classify(rows)
    spec = _spec(out_dir) if spec is None else spec
    title = title or f'Study {html.escape(str(spec.get("name", out_dir.name)))}'
    varying = [p for p in kinds['parameters'] if len(set(analysis.column(rows, p))) > 1]
    parts = [f'<!doctype html><html><head><meta charset="utf-8"><title>{title}</title>'
             f'<style>{CSS}</style></head><body><h1>{title}</h1>',
             f'<p class="meta">{made["kind"]} of {len(rows)} parameter sets over '
             f'{", ".join(html.escape(p) for p in varying) or "no varying parameter"}; '
             f'{len(kinds["margins"])} margins, {len(kinds["passes"])} pass/fail columns; '
             f'edition {html.escape(str(spec.get("edition", "?")))}, T_FME '
             f'{html.escape(str(spec.get("t_fme", "?")))} s. Table: table.csv.</p>']
    if made['kind'] == 'grid':
        parts.append('<h2>Margins over the grid</h2>')
        parts.append(_grid_summary(rows))
        parts.append('<p class="meta">Green passes (margin &gt; 0), red fails; the black line is '
                     'margin 0, dots mark the sets whose requirement passed (Requirement 8 can '
                     'pass with a reduced margin below 0). min_margin is the smallest margin of '
                     'a set over every requirement.</p>')
        if made['maps']:
            parts.append('<div class="maps">' + ''.join(_img(p) for _, p in made['maps']) +
                         '</div>')
        else:
            parts.append('<p>Fewer than two grid axes: no heat maps (see table.csv).</p>')
    else:
        if made['pass_probability']:
            parts.append('<h2>Pass probability</h2>')
            parts.append('<p class="meta">Share of the sampled sets that pass, with the 95 % '
                         'Wilson score interval; a product passes when every requirement of '
                         'its tests passes; a requirement not evaluated counts as not passed. '
                         'Also in pass_probability.csv.</p>')
            parts.append(_probability_table(made['pass_probability']))
        parts.append('<h2>Sensitivity (standardized regression coefficients)</h2>')
        parts.append('<p class="meta">SRC: the change of an output in standard deviations per '
                     'standard deviation of a parameter, from a linear fit of every output on '
                     'all parameters; R&sup2; says how linear the output is (with R&sup2; well '
                     'below 1 the coefficients say less). All of them in sensitivity.csv.</p>')
        figure = out_dir / 'sensitivity.png'
        if figure.exists():
            parts.append(_img(figure))
        parts.append(_sensitivity_table(made['sensitivity']))
    parts.append('</body></html>')
    path = out_dir / 'report.html'
    path.write_text('\n'.join(parts), encoding='utf-8')
    return path
