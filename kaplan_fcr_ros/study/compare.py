"""
Tuning cases side by side: run one programme per case (a unit file, or a shipped case name)
without bags and tabulate the normalised margin of every requirement per case.

A case is a unit file path or one of the study's tuning cases shipped in ``config/units``
(``base``, ``t1``, ``t2``, ``t3``: docs/model.md, "Tuning cases from the study"). Per case
the programme runs through :func:`kaplan_fcr_ros.prequal.programme.run_programme` (its
``results.json`` kept under ``OUT/cases/<case>/``); the table has one row per product and
requirement (the smallest margin over that product's tests and quantities, and whether
every row of it passed) and one column per case. ``compare.csv`` holds that table,
``compare_detail.csv`` every scored row, ``compare.html`` both.
"""

import html
import math
from pathlib import Path

from ..errors import InputError
from ..prequal.report import REQUIREMENT_ORDER
from ..signals.catalog import PRODUCTS
from ..unit_config import PACKAGE_ROOT, UnitConfig
from .analysis import write_csv

CASES_DIR = PACKAGE_ROOT / 'config' / 'units'
#: The shipped tuning cases: name -> unit file.
CASES = {name: CASES_DIR / f'tuning_{name}.yaml' for name in ('base', 't1', 't2', 't3')}


def resolve_case(case):
    """``(label, UnitConfig)`` of a case name (base, t1, t2, t3) or a unit file path."""
    text = str(case)
    if text.lower() in CASES:
        return text.lower(), UnitConfig.load(CASES[text.lower()])
    path = Path(text)
    if not path.is_file():
        raise InputError(f'case {text!r}: neither a shipped case ({", ".join(CASES)}) nor a '
                         'unit file')
    return path.stem, UnitConfig.load(path)


def _labels(names):
    """Unique column labels (a second ``base`` becomes ``base_2``)."""
    out, seen = [], {}
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f'{name}_{seen[name]}')
    return out


def _order(requirement):
    return (REQUIREMENT_ORDER.index(requirement) if requirement in REQUIREMENT_ORDER
            else len(REQUIREMENT_ORDER), requirement)


def scored_rows(document):
    """
    Every checked row of a results document: ``{product, requirement, test, quantity,
    margin, passed}`` (informational rows, ``passed`` None, left out). FCR-D sine sets count
    for the FCR-D product they were run for.
    """
    out = []
    for test in document.get('tests', []):
        where = f'{test.get("id", "")} {test["test"]}'.strip()
        for row in test.get('results', []):
            if row.get('passed') is None:
                continue
            out.append({'product': test['product'], 'requirement': str(row['requirement']),
                        'test': where, 'quantity': row['quantity'], 'margin': row['margin'],
                        'passed': bool(row['passed'])})
    return out


def requirement_margins(document):
    """
    Per product and requirement: ``{(product, requirement): (margin, passed)}`` with the
    smallest margin over its rows (None when no row has one) and whether all its rows passed.
    """
    out = {}
    for row in scored_rows(document):
        key = (row['product'], row['requirement'])
        margin, passed = out.get(key, (None, True))
        if row['margin'] is not None:
            margin = row['margin'] if margin is None else min(margin, row['margin'])
        out[key] = (margin, passed and row['passed'])
    return out


def smallest_margin(document):
    """The smallest margin over every checked requirement row (None when there is none)."""
    margins = [r['margin'] for r in scored_rows(document) if r['margin'] is not None]
    return min(margins) if margins else None


def compare_table(documents):
    """
    ``(rows, detail)`` for ``{label: results document}``: one row per product and
    requirement (``product``, ``requirement``, then per case ``<label>`` the margin and
    ``<label>.passed``), then per product ``prequalified``; and every scored row with one
    margin column per case.
    """
    labels = list(documents)
    per_case = {label: requirement_margins(doc) for label, doc in documents.items()}
    keys = sorted({k for m in per_case.values() for k in m},
                  key=lambda k: (PRODUCTS.index(k[0]) if k[0] in PRODUCTS else 9, _order(k[1])))
    rows = []
    for product, requirement in keys:
        row = {'product': product, 'requirement': requirement}
        for label in labels:
            margin, passed = per_case[label].get((product, requirement), (None, None))
            row[label], row[f'{label}.passed'] = margin, passed
        rows.append(row)
    for product in PRODUCTS:
        if not any(product in (doc.get('summary') or {}) for doc in documents.values()):
            continue
        row = {'product': product, 'requirement': 'prequalified'}
        for label, doc in documents.items():
            summary = (doc.get('summary') or {}).get(product)
            row[label] = summary['prequalified_capacity_mw'] if summary else None
            row[f'{label}.passed'] = summary['prequalified'] if summary else None
            row[f'{label}.status'] = summary.get('status') if summary else None
        rows.append(row)
    row = {'product': 'all', 'requirement': 'smallest margin'}
    for label, doc in documents.items():
        row[label] = smallest_margin(doc)
        row[f'{label}.passed'] = all(r['passed'] for r in scored_rows(doc))
    rows.append(row)
    detail = {}
    for label, doc in documents.items():
        for r in scored_rows(doc):
            key = (r['product'], r['requirement'], r['test'], r['quantity'])
            item = detail.setdefault(key, dict(zip(('product', 'requirement', 'test',
                                                    'quantity'), key)))
            item[label], item[f'{label}.passed'] = r['margin'], r['passed']
    return rows, list(detail.values())


def _cell(value, passed, is_capacity=False, status=None):
    if is_capacity and status in ('incomplete', 'not evaluable'):
        return f'<td>{status}</td>'
    if value is None or (isinstance(value, float) and math.isnan(value)):
        text = '&ndash;'
    else:
        text = f'{value:.2f} MW' if is_capacity else f'{value:+.3f}'
    cls = '' if passed is None else (' class="pass"' if passed else ' class="fail"')
    return f'<td{cls}>{text}</td>'


def _verdict_word(passed, status, capacity):
    """A product's cell: yes/no with its capacity, or the status word when the document
    could not decide (an incomplete test set is no 'no')."""
    if status in ('incomplete', 'not evaluable'):
        return status
    return f'{"yes" if passed else "no"} {capacity:.1f}MW'


def format_table(rows, labels):
    """The comparison as console text: one line per product and requirement."""
    width = max(10, *(len(label) for label in labels))
    lines = [f'{"product":<11} {"requirement":<16}' + ''.join(f' {lb:>{width}}' for lb in labels)]
    for row in rows:
        cells = []
        for label in labels:
            value, passed = row.get(label), row.get(f'{label}.passed')
            if value is None:
                text = '-'
            elif row['requirement'] == 'prequalified':
                text = _verdict_word(passed, row.get(f'{label}.status'), value)
            else:
                text = f'{value:+.3f}{"" if passed else " F"}'
            cells.append(f' {text:>{width}}')
        lines.append(f'{row["product"]:<11} {row["requirement"]:<16}' + ''.join(cells))
    return '\n'.join(lines)


def write_html(path, rows, detail, labels, title, meta):
    """``compare.html``: the table per requirement, then every scored row."""
    head = ''.join(f'<th>{html.escape(label)}</th>' for label in labels)

    def table(items, keys):
        lines = ['<table><tr>' + ''.join(f'<th class="l">{k}</th>' for k in keys) + head +
                 '</tr>']
        for row in items:
            cells = ''.join(f'<td class="l">{html.escape(str(row[k]))}</td>' for k in keys)
            cells += ''.join(_cell(row.get(label), row.get(f'{label}.passed'),
                                   row.get('requirement') == 'prequalified',
                                   row.get(f'{label}.status'))
                             for label in labels)
            lines.append(f'<tr>{cells}</tr>')
        return '\n'.join(lines + ['</table>'])

    from .report import CSS
    text = (f'<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}'
            f'</title><style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>'
            f'<p class="meta">{html.escape(meta)}</p>'
            '<p class="meta">Normalised signed margins (positive passes; green: every row of '
            'the requirement passed, red: one failed; Requirement 8 may pass below 0 with the '
            'reduced margin). Per product and requirement the smallest margin over its tests; '
            '"prequalified" gives the prequalified capacity.</p>'
            '<h2>Per requirement</h2>' + table(rows, ('product', 'requirement')) +
            '<h2>Every scored row</h2>' +
            table(detail, ('product', 'requirement', 'test', 'quantity')) + '</body></html>')
    Path(path).write_text(text, encoding='utf-8')
    return Path(path)


def compare_cases(cases, programme=None, edition=None, settings=None, out='compare',
                  progress=True, units=None):
    """
    Run ``programme`` for every case and write the comparison to ``out``.

    Parameters
    ----------
    cases : list of str
        Case names (base, t1, t2, t3) or unit file paths; or labels when ``units`` is given.
    units : list of UnitConfig, optional
        The units themselves (one per case label), instead of resolving ``cases``.

    Returns
    -------
    dict with ``labels``, ``documents`` (label -> results document), ``rows``, ``detail``
    and the written ``files``.
    """
    from ..prequal.programme import Progress, load_programme, run_programme
    from ..signals.editions import DEFAULT_EDITION
    edition = str(edition or DEFAULT_EDITION)
    if not cases:
        raise InputError('compare: no case given (a case name: base, t1, t2, t3, or a unit '
                         'file)')
    resolved = list(zip(cases, units)) if units is not None else \
        [resolve_case(c) for c in cases]
    load_programme(programme)  # a bad programme is an input error before anything runs
    labels = _labels([str(label) for label, _ in resolved])
    out = Path(out)
    documents = {}
    for label, (_name, unit) in zip(labels, resolved):
        document, _scored, _groups = run_programme(
            programme, unit, edition, out / 'cases' / label, settings,
            progress=Progress(f'compare {label}', enabled=bool(progress)), bags=False)
        documents[label] = document
    rows, detail = compare_table(documents)
    out.mkdir(parents=True, exist_ok=True)
    columns = [c for label in labels for c in (label, f'{label}.passed')]
    files = [write_csv(out / 'compare.csv', rows, ['product', 'requirement'] + columns),
             write_csv(out / 'compare_detail.csv', detail,
                       ['product', 'requirement', 'test', 'quantity'] + columns)]
    name = next(iter(documents.values()))['programme']
    t_fme = settings.applied_t_fme_s if settings else 1.0
    meta = (f'programme {name}, edition {edition}, T_FME {t_fme:g} s; cases: ' +
            ', '.join(f'{label} ({unit.source})' for label, (_n, unit) in zip(labels, resolved)))
    files.append(write_html(out / 'compare.html', rows, detail, labels,
                            f'Compare {", ".join(labels)}', meta))
    return {'labels': labels, 'documents': documents, 'rows': rows, 'detail': detail,
            'files': files}
