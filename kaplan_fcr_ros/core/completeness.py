"""
Completeness of a product's test set: what the edition requires for a prequalification
(``required`` in ``config/requirements/<edition>.yaml``) against the tests a results document
holds. A product is prequalified only on a complete set; otherwise it is ``incomplete`` and
every missing test is named.

The rule, per product (docs/requirements.md, "The required test set"):

* **Operating points.** The tests scored one by one (FCR-N steps, FCR-D ramps) at ``droops``
  droops: the lowest and the highest droop among the product's tests stand for the unit's
  setting range, so a set at one droop only lacks the other. At each of these two droops
  ``loads_per_droop`` distinct loads (initial guide-vane openings, compared to 1e-4 pu): a
  low and a high load. A test whose droop or load is not known (a log scored without them)
  cannot be placed and is named.
* **Endurance.** ``endurance`` of the product's tests with the endurance hold (run metadata
  ``endurance``; for a log, from the event times: a ``P_ss,1`` hold of more than 600 s, a
  ramp-3 hold stretched by more than half the edition's ``hold_extra_endurance_s``).
* **Combination.** With ``combination`` and FCR-N tested in the same document, each FCR-D
  test at the highest droop runs with FCR-N active beside it (ramps 7 and 8: an FCR-N droop
  in its operating point).
* **Sine set.** The product's own sine set, or else the set of ``sine_shared_with`` (one
  FCR-D sine test covers both directions when up and down share their parameters): its rows
  are then *borrowed* and said so. The set must hold every period of the edition's sine table;
  for FCR-D the periods of ``fcr_d_mode_shift_only_s`` only when the unit shifts modes.
"""

from ..evaluation.events import endurance_of
from ..kinds import names_a_single_test
from ..signals.editions import load_edition, missing_sine_periods
from ..sim.spec import product_droop

#: Loads closer than this (pu of guide-vane opening) count as one load.
LOAD_RESOLUTION = 1e-4
#: Droops closer than this (pu) count as one droop.
DROOP_RESOLUTION = 1e-6
#: Requirements a sine set scores (borrowed with it).
SINE_REQUIREMENTS = ('8', '9', '10')


def required_set(edition, product):
    """The edition's ``required`` entry of ``product`` (a dict), or None."""
    data = edition if isinstance(edition, dict) else load_edition(edition)
    return (data.get('required') or {}).get(product)


def tested_droop_of(test):
    """The droop under test of a test dict (the one rule: :func:`sim.spec.product_droop`)."""
    return product_droop(test.get('product'), test.get('operating_point') or {})


def _pct(droop):
    return f'{100 * droop:.3g} %'


def _name(test):
    return f'test {test.get("id") or "?"} ({test["test"]})'


def sine_sets_for(product, sets, edition):
    """
    ``(sets, borrowed_from)``: the sine sets that score Requirements 8-10 for ``product``:
    its own, or else those of the product the edition lets share them (``borrowed_from``
    names it; None for the product's own sets or when there are none).
    """
    own = [s for s in sets if _product(s) == product]
    if own:
        return own, None
    spec = required_set(edition, product) or {}
    other = spec.get('sine_shared_with')
    if other and other != 'none':
        shared = [s for s in sets if _product(s) == other]
        if shared:
            return shared, other
    return [], None


def _product(item):
    return item['product'] if isinstance(item, dict) else item.product


def check_product(product, singles, sets, edition, mode_shift=True, fcr_n_tested=False):
    """
    The completeness of one product's test set.

    Parameters
    ----------
    product : str
    singles : list of dict
        Test dicts of the document scored one by one (every product; ``id``, ``test``,
        ``product``, ``operating_point``, ``endurance``).
    sets : list of dict
        Sine-set dicts of the document (every product; ``sine`` rows with ``period_s``).
    edition : str or dict
    mode_shift : bool
        Whether the unit shifts modes (FCR-D then needs the long sine periods too).
    fcr_n_tested : bool
        Whether FCR-N is tested in the same document (combination tests are then required).

    Returns
    -------
    dict with ``complete`` (bool), ``missing`` (list of ``{'what', 'text'}``), ``borrowed``
    (list of ``{'requirements', 'from', 'test', 'text'}``).
    """
    data = edition if isinstance(edition, dict) else load_edition(edition)
    spec = required_set(data, product)
    if spec is None:
        return {'complete': True, 'missing': [], 'borrowed': []}
    kind = spec['kind']
    own = [t for t in singles if t.get('product') == product and names_a_single_test(t['test'])]
    missing = []

    def need(what, text):
        missing.append({'what': what, 'text': text})

    # Operating points: the lowest and highest droop, a low and a high load at each.
    placed = []
    for t in own:
        droop, load = tested_droop_of(t), (t.get('operating_point') or {}).get('load_gv')
        if not droop or load is None:
            need('operating point', f'{_name(t)} has no known '
                 f'{"droop" if not droop else "load"}: it cannot be placed among the required '
                 'operating points (give the droop and initial_gv)')
        else:
            placed.append((float(droop), float(load), t))
    droops = sorted({round(d / DROOP_RESOLUTION) * DROOP_RESOLUTION for d, _l, _t in placed})
    if not placed:
        need('operating point', f'no {product} {kind} test: {spec["droops"]} droops (the lowest '
             f'and the highest of the setting range) x {spec["loads_per_droop"]} loads (low and '
             f'high) = {spec["droops"] * spec["loads_per_droop"]} {kind} tests needed')
    else:
        if len(droops) < spec['droops']:
            need('operating point', f'{product} {kind} tests at {len(droops)} droop(s) '
                 f'({", ".join(_pct(d) for d in droops)}): {spec["droops"]} needed, the lowest and '
                 'the highest of the unit\'s setting range')
        extremes = [droops[0]] if len(droops) == 1 else [droops[0], droops[-1]]
        for droop in extremes:
            loads = sorted({round(load / LOAD_RESOLUTION) * LOAD_RESOLUTION
                            for d, load, _t in placed if abs(d - droop) < DROOP_RESOLUTION})
            if len(loads) < spec['loads_per_droop']:
                need('operating point', f'{product} {kind} at {_pct(droop)} droop: tested at '
                     f'{len(loads)} load(s) (Y0 {", ".join(f"{y:.2f}" for y in loads)}), '
                     f'{spec["loads_per_droop"]} needed (a low and a high load)')
    # Endurance.
    enduring = [t for t in own if t.get('endurance') is True]
    if len(enduring) < spec['endurance']:
        unknown = [t for t in own if t.get('endurance') is None]
        text = (f'no endurance {product} {kind} test ({spec["endurance"]} needed: the '
                f'endurance hold of the edition\'s sequence)')
        if unknown:
            text += (f'; whether {", ".join(_name(t) for t in unknown)} '
                     f'{"is" if len(unknown) == 1 else "are"} one cannot be told')
        need('endurance', text)
    # Combination tests at the highest droop, when FCR-N is tested too.
    if spec.get('combination') and fcr_n_tested and len(droops) >= 2:
        for d, load, t in placed:
            if abs(d - droops[-1]) < DROOP_RESOLUTION and \
                    not (t.get('operating_point') or {}).get('fcr_n_droop'):
                need('combination', f'{_name(t)} at the highest droop ({_pct(d)}, Y0 '
                     f'{load:.2f}) runs without FCR-N: with FCR-N offered too, it is tested '
                     'with FCR-N active beside it (ramps 7 and 8)')
    # The sine set.
    found, borrowed_from = sine_sets_for(product, sets, data)
    borrowed = []
    if not found:
        other = spec.get('sine_shared_with')
        also = f' (or a {other} set, which the edition lets stand in for it)' \
            if other and other != 'none' else ''
        need('sine set', f'no {product} sine test set{also}: Requirements 8, 9 and 10 are '
             'not checked')
    else:
        if borrowed_from:
            for s in found:
                borrowed.append({
                    'requirements': list(SINE_REQUIREMENTS), 'from': borrowed_from,
                    'test': s.get('id') or s['test'],
                    'text': f'Requirements 8, 9 and 10 of {product} are borrowed from the '
                            f'{borrowed_from} sine set ({_name(s)}): the edition lets one '
                            'FCR-D sine test cover both directions when up and down share '
                            'their parameters'})
        absent = missing_sine_periods(
            product, [r['period_s'] for s in found for r in (s.get('sine') or [])],
            mode_shift, data)
        if absent:
            why = ''
            only = {float(x) for x in data['sequences']['sine'].get('fcr_d_mode_shift_only_s')
                    or []}
            if product != 'fcr-n' and any(p in only for p in absent):
                why = ' (the longest ones because the unit shifts modes)'
            need('sine period', f'{product} sine set lacks the period(s) '
                 f'{", ".join(f"{p:g}" for p in absent)} s of the edition\'s table{why}')
    return {'complete': not missing, 'missing': missing, 'borrowed': borrowed}


def statement(summary):
    """One sentence on the completeness of a document's products (its ``summary``)."""
    incomplete = {p: s for p, s in summary.items() if not s.get('complete', True)}
    if not summary:
        return 'incomplete: no product was tested'
    if not incomplete:
        borrowed = [p for p, s in summary.items() if s.get('borrowed')]
        text = ('complete: every test the edition requires for ' +
                ', '.join(summary) + ' is in this document')
        if borrowed:
            text += ' (' + ', '.join(f'{p} with borrowed sine rows' for p in borrowed) + ')'
        return text
    return 'incomplete: ' + '; '.join(
        f'{p} lacks {len(s["missing"])} required test(s)' for p, s in incomplete.items()) + \
        ': no capacity can be prequalified for ' + ', '.join(incomplete) + ' from this document'


def document_completeness(summary):
    """The ``completeness`` block of a results document, from its summary."""
    return {'complete': all(s.get('complete', True) for s in summary.values()) and
            bool(summary),
            'text': statement(summary),
            'products': {p: {'complete': s.get('complete', True),
                             'missing': s.get('missing', []),
                             'borrowed': s.get('borrowed', [])}
                         for p, s in summary.items()}}


def unit_mode_shift(unit, singles):
    """Whether the unit shifts modes: the unit's setting when known, else what its FCR-D
    tests ran with (their operating point), else True (the long periods are then asked
    for, and the text says why)."""
    if unit is not None:
        return bool(unit.get('governor.mode_shift.enabled'))
    flags = [(t.get('operating_point') or {}).get('mode_shift') for t in singles
             if str(t.get('product', '')).startswith('fcr-d')]
    flags = [f for f in flags if isinstance(f, bool)]
    return any(flags) if flags else True


__all__ = ['check_product', 'document_completeness', 'endurance_of', 'required_set',
           'sine_sets_for', 'statement', 'tested_droop_of', 'unit_mode_shift']
