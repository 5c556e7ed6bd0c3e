"""
What the report says about a results document, as plain text: the HTML page
(:mod:`.report`) and the PDF (:mod:`.pdf`) render the same items.

Every helper reads what the document holds and copes with keys an older ``results.json``
lacks: ``provenance`` (:mod:`kaplan_fcr_ros.provenance`), ``completeness`` and a summary's
``status``, ``missing`` and ``borrowed``, a test's ``origin``.
"""

from ..core.status import limit_text, row_verdict
from ..core.summary import HARD, product_status
from ..core.diagnosis import margin_basis

#: Requirements in the order the summary shows them.
REQUIREMENT_ORDER = ['1', '1b', '2', '3', 'drop-back', '4', '8', '9', '10', '12', '13']

#: The product status of a summary (``summary[product]['status']``) and how it is shown.
STATUS_CLASS = {'prequalified': 'pass', 'not prequalified': 'fail', 'incomplete': 'warn',
                'not evaluable': 'warn'}


def plain(x, digits=3):
    """A value as text: numbers with ``digits`` decimals, ranges as ``a .. b``, None as -."""
    if x is None:
        return '\u2013'
    if isinstance(x, (list, tuple)):
        return ' .. '.join(plain(v, digits) for v in x)
    if isinstance(x, bool):
        return 'yes' if x else 'no'
    if isinstance(x, (int, float)):
        return f'{x:.{digits}f}'
    return str(x)


def percent(x):
    """A signed fraction as a percentage (``+12.3 %``)."""
    return '\u2013' if x is None else f'{100 * x:+.1f} %'


def verdict(passed):
    """``('pass' | 'FAIL' | '-', css class)`` of a verdict."""
    return row_verdict(passed, '\u2013'), ('na' if passed is None else
                                            'pass' if passed else 'fail')


def product_status_of(summary):
    """A product's status word: the one its summary entry records, else (a document written
    before statuses were recorded) the rule that records it (core/summary.product_status)."""
    return summary.get('status') or product_status(summary)


def _software(software):
    text = f'{software.get("name", "kaplan_fcr_ros")} {software.get("version", "?")}'
    if software.get('commit'):
        text += f', commit {software["commit"]}'
        if software.get('dirty'):
            text += ' with uncommitted changes'
        elif software.get('dirty') is None:
            text += ' (uncommitted changes unknown)'
    else:
        text += ', commit unknown (not run from a git checkout)'
    return text


def _fme(assumptions):
    if assumptions.get('fme_in_loop'):
        return 'FME in the loop (test signal through the FME): no F_FME correction'
    t_fme = assumptions.get('t_fme_s') or 0.0
    if t_fme:
        return f'T_FME = {t_fme:g} s: F(jw) multiplied by 1/({t_fme:g} s + 1)'
    return 'T_FME = 0 s: no F_FME correction'


def origins(document):
    """``'simulation (all 14 tests)'`` or, when they differ, the tests of each origin."""
    by = {}
    for test in document['tests']:
        by.setdefault(test.get('origin') or 'not recorded', []).append(str(test['id']))
    if len(by) == 1:
        origin, ids = next(iter(by.items()))
        return f'{origin} (all {len(ids)} tests)' if len(ids) > 1 else f'{origin} (1 test)'
    return '; '.join(f'{origin}: test{"s" if len(ids) > 1 else ""} {", ".join(ids)}'
                     for origin, ids in sorted(by.items()))


def describe_device(device):
    """One line for a document's ``device_under_test`` (a programme run on the node graph,
    :mod:`kaplan_fcr_ros.ros.programme`): the governor, how it ran, against what; '' for
    none (an in-process programme, a campaign)."""
    if not isinstance(device, dict):
        return ''
    kind = device.get('governor')
    names = ', '.join(str(n) for n in device.get('names') or []) or 'name not recorded'
    text = {'builtin': 'the built-in governor', 'external': f'governor node {names}',
            'modbus': f'governor PLC {names}'}.get(kind, f'{kind} governor {names}')
    plc = device.get('plc')
    if isinstance(plc, dict):
        port = plc.get('port') or "the map's port"
        text += (f' at {plc.get("host")}:{port}, map {plc.get("map")} (SHA-256 '
                 f'{plc.get("map_sha256")})')
    return (f'{text}; on the node graph, {device.get("mode")} mode, {device.get("layout")} '
            f'layout, namespace {device.get("namespace")}; against the simulated plant')


def provenance_items(document):
    """
    ``[(label, text, monospace)]``: the provenance of the document, for a two-column table;
    one item saying it is not recorded when the document predates it.
    """
    record = document.get('provenance')
    if not record:
        return [('Provenance', 'not recorded: this results document was written by a version '
                 'that did not record software, date and input hashes', False),
                ('Origin', origins(document), False)]
    items = [('Software', _software(record.get('software') or {}), False),
             ('Run date (UTC)', record.get('created') or 'not recorded', False),
             ('Kind of run', record.get('kind') or '', False)]
    if document.get('device_under_test'):
        items.append(('Device under test', describe_device(document['device_under_test']),
                      False))
    unit = record.get('unit')
    if unit:
        items.append(('Unit file', unit.get('source') or 'built-in defaults (no unit file)',
                      False))
        if unit.get('sha256'):
            items.append(('Unit file SHA-256', unit['sha256'], True))
        items.append(('Characteristic', unit.get('characteristic') or '', False))
        if unit.get('characteristic_sha256'):
            items.append(('Characteristic SHA-256', unit['characteristic_sha256'], True))
    else:
        items.append(('Unit file', 'none given (capacities from the manifest or the logs)',
                      False))
    for key, label in (('programme', 'Programme'), ('manifest', 'Manifest')):
        if record.get(key):
            items.append((label, record[key].get('path') or '', False))
            items.append((f'{label} SHA-256', record[key].get('sha256') or 'not a file', True))
    inputs = record.get('inputs') or []
    items.append(('Input logs', f'{len(inputs)} (table below)' if inputs else
                  'none: every run simulated by this software (its bags are outputs)', False))
    items.append(('Origin', origins(document), False))
    assumptions = record.get('assumptions') or {}
    items += [('Requirements edition', str(assumptions.get('edition', document['edition'])),
               False),
              ('Frequency measurement (FME)', _fme(assumptions), False),
              ('Requirement 9 judged', assumptions.get('requirement_9_range') or '', False)]
    return items


def input_rows(document):
    """``[(path, kind, sha256)]`` of the input logs."""
    record = document.get('provenance') or {}
    return [(i['path'], i.get('kind', ''), i.get('sha256') or '\u2013')
            for i in record.get('inputs') or []]


def completeness(document):
    """
    The completeness statement, normalised.

    Returns
    -------
    dict
        ``known`` (the document says), ``complete`` (bool or None), ``text``, and
        ``products``: ``{product: {'status', 'complete', 'missing', 'borrowed'}}`` (from
        ``completeness['products']``, else the summary's ``missing`` / ``borrowed``).
    """
    given = document.get('completeness')
    given_products = (given or {}).get('products') or {}
    summary = document.get('summary') or {}
    products = {}
    for product in list(summary) + [p for p in given_products if p not in summary]:
        s, c = summary.get(product, {}), given_products.get(product, {})
        missing = c.get('missing', s.get('missing')) or []
        borrowed = c.get('borrowed', s.get('borrowed')) or []
        status = product_status_of(s) if s else 'incomplete'
        products[product] = {'status': status, 'complete': c.get('complete', not missing),
                             'missing': missing, 'borrowed': borrowed}
    complete = None if given is None else bool(given.get('complete'))
    text = (given or {}).get('text') or ''
    for word in ('complete: ', 'incomplete: '):  # the box's heading says it already
        if text.startswith(word):
            rest = text[len(word):]
            text = rest[:1].upper() + rest[1:]
    return {'known': given is not None, 'complete': complete, 'text': text,
            'products': products}


def _requirements(item):
    names = [str(r) for r in item.get('requirements') or []]
    return f'Requirement{"s" if len(names) > 1 else ""} {", ".join(names)}'


def completeness_items(document):
    """The completeness statement's list: each missing test, each borrowed verdict."""
    items = []
    for product, p in completeness(document)['products'].items():
        items += [f'{product}: missing {m.get("what", "")}: {m.get("text", "")}'
                  for m in p['missing']]
        items += [f'{product}: {_requirements(b)} borrowed from {b.get("from", "")}: '
                  f'{b.get("text", "")}' for b in p['borrowed']]
    return items


def reduced_requirements(entry):
    """The requirements of a product's summary ``entry`` that fail at the full capacity while
    the product is prequalified: those with a reduction factor (not ``HARD``), which the
    capacity reduced by K_red answers (the console says "reduced by K_red")."""
    if not entry.get('prequalified'):
        return []
    return [r for r, ok in entry['requirements'].items() if ok is False and r not in HARD]


def reduced_notes(document):
    """Under the summary: why a prequalified product's cell says FAIL (K_red)."""
    return [f'{s["product"]}, {", ".join(f"Requirement {r}" for r in reduced)}: FAIL (K_red): '
            f'fails at the full dP_theo; the product is prequalified at the capacity reduced '
            f'by K_red,ss {plain(s["k_red_ss"])} and K_red,dyn {plain(s["k_red_dyn"])}, within '
            'their allowed range'
            for s in document['summary'].values()
            for reduced in [reduced_requirements(s)] if reduced]


def borrowed_notes(document):
    """Under the summary: which verdicts are borrowed, from where, and why."""
    return [f'{product}, {_requirements(b)}: borrowed from {b.get("from", "")}: '
            f'{b.get("text", "")}'
            for product, p in completeness(document)['products'].items()
            for b in p['borrowed']]


def borrowed_cells(document):
    """``{(product, requirement): borrowed item}``: verdicts a product takes from another."""
    out = {}
    for product, c in completeness(document)['products'].items():
        for item in c['borrowed']:
            for requirement in item.get('requirements') or []:
                out[(product, str(requirement))] = item
    return out


def lent_by(document, test):
    """The borrowed items that take their verdicts from ``test``'s product."""
    return [dict(item, product=product) for product, c in
            completeness(document)['products'].items() for item in c['borrowed']
            if item.get('from') == test['product'] and product != test['product']]


def summary_header():
    return (['product'] + [f'Req {r}' if r != 'drop-back' else 'drop-back'
                           for r in REQUIREMENT_ORDER] +
            ['K_red,ss', 'K_red,dyn', 'status', 'capacity (MW)'])


def summary_rows(document):
    """
    Per product: ``[(text, css class)]`` cells in the order of :func:`summary_header`; a
    borrowed verdict has class ``'<class> borrowed'`` and its text marked ``(borrowed)``.
    """
    borrowed = borrowed_cells(document)
    rows = []
    for product, s in document['summary'].items():
        cells = [(s['product'], 'l')]
        reduced = set(reduced_requirements(s))
        for r in REQUIREMENT_ORDER:
            text, cls = verdict(s['requirements'].get(r))
            if r in reduced:
                text = f'{text} (K_red)'
            if (product, r) in borrowed:
                text, cls = f'{text} (borrowed)', f'{cls} borrowed'
            cells.append((text, cls))
        status = product_status_of(s)
        cells += [(plain(s['k_red_ss']), ''), (plain(s['k_red_dyn']), ''),
                  (status, STATUS_CLASS.get(status, '')),
                  (plain(s['prequalified_capacity_mw'], 2), '')]
        rows.append(cells)
    return rows


def failure_header():
    return ['req', 'test', 'direction', 'quantity', 'value', 'limit', 'unit', 'margin (%)',
            'margin of']


def failure_rows(failures):
    return [[f['requirement'], f'{f["id"]} {f["test"]}', f['direction'], f['quantity'],
             plain(f['value']), limit_text(f), f['unit'], percent(f['margin']),
             f['margin_basis']] for f in failures]


def test_header():
    return ['req', 'quantity', 'value', 'limit', 'unit', 'margin (%)', 'margin of',
            'verdict', 'note']


def test_rows(document, test):
    """``[(cells, verdict class)]`` of a test's result rows, margins in % of their basis."""
    lent = {str(r): item for item in lent_by(document, test)
            for r in item.get('requirements') or []}
    rows = []
    for r in test['results']:
        note = r.get('note', '')
        if r['requirement'] in lent:
            item = lent[r['requirement']]
            note = '; '.join(n for n in (note, f'also the verdict of {item["product"]} '
                                         '(borrowed)') if n)
        text, cls = verdict(r['passed'])
        rows.append(([r['requirement'], r['quantity'], plain(r['value']), limit_text(r),
                      r['unit'], percent(r['margin']),
                      margin_basis(r) if r['margin'] is not None else '', text, note], cls))
    return rows


def droop_text(product, droop):
    """``FCR-N droop 4 %`` (droops in % in the report, as on the console), ``FCR-D off`` for
    a product off in the run (droop 0), ``FCR-D droop -`` where the record does not say."""
    if droop is None:
        return f'{product} droop -'
    if not droop:
        return f'{product} off'
    return f'{product} droop {100 * float(droop):.3g} %'


def test_meta(test):
    """The line under a test's heading: operating point, dP_theo, files, origin, notes."""
    op = test['operating_point']
    text = (f'Y0 = {plain(op.get("load_gv"), 2)} pu GV opening, '
            f'{droop_text("FCR-N", op.get("fcr_n_droop"))}, '
            f'{droop_text("FCR-D", op.get("fcr_d_droop"))}, dP_theo = '
            f'{plain(test["capacity_mw"], 3)} MW')
    if test.get('capacity_source'):
        text += f' ({test["capacity_source"]["text"]})'
    text += '. '
    if test.get('origin'):
        text += f'Origin: {test["origin"]}. '
    governors = test.get('governor')
    for gov in governors if isinstance(governors, list) else [governors] if governors else []:
        text += f'Governor: {gov.get("kind")} {gov.get("name")}, {gov.get("mode")} mode. '
    if test.get('file'):
        text += f'File {test["file"]}. '
    if test.get('files'):
        text += f'Files {", ".join(test["files"])}. '
    return text + ' '.join(test.get('notes', []))


def sine_header():
    return ['period (s)', 'amplitude (MW)', 'phase (deg)', '|F| normalised', 'linearity']


def sine_rows(test):
    return [[plain(r['period_s'], 0), plain(r['amplitude_mw']), plain(r['phase_deg'], 1),
             plain(r['gain_normalized']), plain(r['linearity'])] for r in test.get('sine', [])]
