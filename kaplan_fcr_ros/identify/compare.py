"""
Closing the loop (``kaplan-fcr prequal --unit FITTED --measured RESULTS.json``): the fitted
model's programme is the prediction for the real unit; this compares it, per product and
requirement, with the verdicts scored from the unit's own logs.

Both sides are aggregated the same way: a requirement passes for a product when every scored
row of it passes in every test of that product; the margin shown is the smallest (signed,
normalised: positive passes). A requirement only one side scored is listed as not compared.
Agreeing rows are not agreeing verdicts: when the measured file is a results document (with a
summary), the products' statuses are compared too (``products``), so an incomplete campaign
never "agrees" with a prequalified programme.
"""

import json
from pathlib import Path

from ..core.status import row_verdict
from ..errors import InputError
from ..input_files import RESULTS_BYTES, read_text


def load_measured(path):
    """Test results from ``score --json`` (a list) or a results document (``tests``)."""
    path = Path(path)
    text = read_text(path, f'--measured {path}', RESULTS_BYTES, 'a results JSON')
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f'--measured {path}: not JSON (line {exc.lineno}: {exc.msg}); '
                         'expected the results JSON of `kaplan-fcr score --json`') from None
    tests = data.get('tests') if isinstance(data, dict) else data
    if not isinstance(tests, list) or not all(isinstance(t, dict) and 'results' in t
                                              for t in tests):
        raise InputError(f'--measured {path}: expected a list of test results (each with '
                         "'product' and 'results'), as `kaplan-fcr score --json` writes")
    return tests


def verdicts(tests):
    """``{(product, requirement): (passed, min margin)}`` over scored rows."""
    out = {}
    for test in tests:
        product = test.get('product', '')
        for row in test.get('results', []):
            if row.get('passed') is None:
                continue
            key = (product, str(row['requirement']))
            passed, margin = out.get(key, (True, None))
            m = row.get('margin')
            if m is not None:
                margin = m if margin is None else min(margin, m)
            out[key] = (passed and bool(row['passed']), margin)
    return out


def compare(predicted_tests, measured_tests):
    """Rows of product, requirement, predicted and measured verdict and margin, agreement."""
    pred, meas = verdicts(predicted_tests), verdicts(measured_tests)
    rows = []
    for key in sorted(set(pred) | set(meas)):
        p, m = pred.get(key), meas.get(key)
        rows.append({'product': key[0], 'requirement': key[1],
                     'predicted_passed': None if p is None else p[0],
                     'predicted_margin': None if p is None else p[1],
                     'measured_passed': None if m is None else m[0],
                     'measured_margin': None if m is None else m[1],
                     'agree': None if p is None or m is None else p[0] == m[0]})
    compared = [r for r in rows if r['agree'] is not None]
    return {'rows': rows, 'compared': len(compared),
            'agree': sum(1 for r in compared if r['agree']),
            'differ': [f'{r["product"]} {r["requirement"]}' for r in compared
                       if not r['agree']]}


def _v(passed):
    return row_verdict(passed, '&ndash;')


def html_section(comparison, source):
    """The report's section for the comparison (every value escaped: markupsafe's
    ``Markup.format``, as the report itself is built)."""
    from markupsafe import Markup
    dash = Markup('&ndash;')
    body = []
    for r in comparison['rows']:
        cls = '' if r['agree'] is None else ('pass' if r['agree'] else 'fail')
        pm = dash if r['predicted_margin'] is None else f'{r["predicted_margin"]:.3f}'
        mm = dash if r['measured_margin'] is None else f'{r["measured_margin"]:.3f}'
        agree = {None: 'not compared', True: 'yes', False: 'NO'}[r['agree']]
        body.append(Markup('<tr><td class="l">{}</td><td>{}</td><td>{}</td><td>{}</td>'
                           '<td>{}</td><td>{}</td><td class="{}">{}</td></tr>').format(
            r['product'], r['requirement'], Markup(_v(r['predicted_passed'])), pm,
            Markup(_v(r['measured_passed'])), mm, cls, agree))
    return Markup('<h2>Fitted model against the measured results</h2><p class="meta">'
                  'Prediction: this programme on the unit file; measured: {}. They agree on '
                  '{} of {} requirements scored by both.</p><table><tr><th class="l">product'
                  '</th><th>requirement</th><th>model</th><th>model margin</th><th>measured'
                  '</th><th>measured margin</th><th>agree</th></tr>{}</table>').format(
        str(source), comparison['agree'], comparison['compared'], Markup('').join(body))


def product_verdicts(predicted, measured):
    """
    Per product, the two documents' statuses (``prequalified``, ``not prequalified``,
    ``incomplete``, ``not evaluable``: core/summary.py) and whether they agree; a product
    only one side has, or a measured list of tests without a summary, is not compared.
    """
    mine = (predicted or {}).get('summary') or {}
    theirs = (measured or {}).get('summary') or {} if isinstance(measured, dict) else {}
    rows = []
    for product in sorted(set(mine) | set(theirs)):
        p, m = mine.get(product, {}).get('status'), theirs.get(product, {}).get('status')
        rows.append({'product': product, 'predicted': p, 'measured': m,
                     'agree': None if p is None or m is None else p == m})
    return rows


def add_to_report(out, document, measured_path):
    """Compare, store under ``comparison`` in ``results.json`` and add it to the report."""
    measured = load_measured(measured_path)
    comparison = compare(document['tests'], measured)
    comparison['measured'] = str(measured_path)
    try:
        whole = json.loads(read_text(measured_path, f'--measured {measured_path}',
                                     RESULTS_BYTES))
    except (OSError, ValueError):  # InputError too
        whole = None
    comparison['products'] = product_verdicts(document, whole)
    document['comparison'] = comparison
    out = Path(out)
    (out / 'results.json').write_text(json.dumps(document, indent=1))
    report = out / 'report.html'
    if report.exists():
        text = report.read_text()
        section = html_section(comparison, measured_path)
        text = text.replace('</body>', section + '</body>') if '</body>' in text \
            else text + section
        report.write_text(text)
    return comparison
