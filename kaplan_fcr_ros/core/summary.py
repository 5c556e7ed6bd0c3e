"""
The summary of a results document, per product and direction: requirement verdicts, the
reduction factors, the prequalified capacity, the completeness of the test set and the
product's status. One rule for every path (prequal, campaigns, sweeps, compare, tune).

Status of a product (``status``):

* ``incomplete``: the edition's required test set is not all there
  (:mod:`~kaplan_fcr_ros.core.completeness`); ``missing`` names each missing test;
* ``not evaluable``: a test could not be scored, or a requirement row could not be checked;
* ``prequalified``: complete, every requirement passes with reduction factors in range;
* ``not prequalified``: otherwise.

``prequalified`` (bool) is True only for the status ``prequalified``; the capacity is then
``min(K_red,ss, K_red,dyn) * k_granted * |dP_theo|`` at the smallest tested point.
"""

from .. import PRODUCTS as ALL_PRODUCTS
from ..kinds import names_a_single_test
from ..signals.editions import load_edition
from .completeness import check_product, sine_sets_for, unit_mode_shift

#: Requirements without a reduction factor: failing one fails the product. docs/requirements.md
#: names 4, 8 and 10; 12, 13 and the drop-back rule have none either. 1b (the combination test,
#: filed under Requirement 1) is reduced by K_red,ss like Requirement 1 (evaluation/ramp.py).
HARD = ('4', '8', '10', '12', '13', 'drop-back')
#: The products and the direction each is summarised for, in the summary's order.
PRODUCTS = tuple(zip(ALL_PRODUCTS, ('both', 'up', 'down')))
#: Product statuses, from the most to the least settled.
STATUSES = ('prequalified', 'not prequalified', 'not evaluable', 'incomplete')


def product_status(entry):
    """The status word of one product's summary entry (see the module docstring)."""
    if not entry.get('complete', True):
        return 'incomplete'
    if entry.get('not_evaluable') or entry.get('not_evaluated'):
        return 'not evaluable'
    return 'prequalified' if entry.get('prequalified') else 'not prequalified'


def summarise(tests, sine_groups, edition, unit=None):
    """
    Per product and direction: requirement verdicts, reduction factors, capacity,
    completeness and status.

    Parameters
    ----------
    tests : list of TestResult
        The tests scored one by one (steps, ramps; replays are left out).
    sine_groups : list of TestResult
        The sine sets (each one ``F(jw)``).
    edition : str or dict
    unit : UnitConfig or dict, optional
        The unit (whether it shifts modes decides FCR-D's required sine periods).

    Returns
    -------
    dict product -> summary entry (products without any test are left out).
    """
    data = edition if isinstance(edition, dict) else load_edition(edition)
    red = data['limits']['reduction']
    singles = [t.entry() for t in tests]
    sets = [g.entry() for g in sine_groups]
    mode_shift = unit_mode_shift(unit, singles)
    fcr_n_tested = any(t.product == 'fcr-n' for t in list(tests) + list(sine_groups))
    summary = {}
    for product, direction in PRODUCTS:
        own = [t for t in tests if t.product == product and names_a_single_test(t.test)]
        sines, borrowed_from = sine_sets_for(product, sine_groups, data)
        if not own and not any(g.product == product for g in sine_groups):
            continue
        verdicts = {}
        for t in own + sines:
            for r in t.results:
                if r.passed is None:
                    continue
                verdicts[r.requirement] = verdicts.get(r.requirement, True) and r.passed
        not_evaluable = [t.test for t in own + sines if not t.evaluable]
        # Rows that could not be checked (e.g. 1b without an FCR-N capacity) block the verdict.
        not_evaluated = sorted({r.requirement for t in own + sines for r in t.results
                                if r.passed is None and r.note.startswith('not evaluable')})
        # FCR-N accepted with the reduced stability margin is granted a fraction of capacity.
        k_granted = min((g.reduction.get('k_granted', 1.0) for g in sines), default=1.0)
        limits = red['fcr-n' if product == 'fcr-n' else 'fcr-d']
        k_ss = [t.reduction.get('k_red_ss') for t in own if 'k_red_ss' in t.reduction]
        k_dyn = [t.reduction.get('k_red_dyn') for t in own + sines
                 if 'k_red_dyn' in t.reduction]
        k_red_ss = None if None in k_ss else min(k_ss, default=1.0)
        k_red_dyn = None if None in k_dyn else min(k_dyn, default=1.0)
        hard_failed = [req for req in HARD if verdicts.get(req) is False]
        points = []
        for t in own:
            ks = t.reduction.get('k_red_ss', 1.0)
            k = None if ks is None or k_red_dyn is None else min(ks, k_red_dyn)
            points.append({'test': t.test, 'operating_point': t.operating_point,
                           'dP_theo_mw': t.capacity_mw, 'k_red': k,
                           'capacity_mw': None if k is None else k * k_granted * t.capacity_mw})
            source = t.extra.get('capacity_source')
            if source:  # a log's dP_theo: where it came from (prequal/campaign.py)
                points[-1]['capacity_source'] = source['text']
        complete = check_product(product, singles, sets, data, mode_shift, fcr_n_tested)
        passing = (not hard_failed and not not_evaluable and not not_evaluated
                   and k_red_ss is not None and k_red_dyn is not None
                   and k_red_ss >= limits['min'])
        prequalified = passing and complete['complete']
        capacities = [p['capacity_mw'] for p in points if p['capacity_mw'] is not None]
        entry = {
            'product': product, 'direction': direction,
            'requirements': verdicts,
            'failed_without_reduction': hard_failed,
            'not_evaluable': not_evaluable,
            'not_evaluated': not_evaluated,
            'k_red_ss': k_red_ss, 'k_red_dyn': k_red_dyn,
            'k_granted': k_granted,
            'points': points,
            'prequalified': bool(prequalified),
            'prequalified_capacity_mw': min(capacities) if prequalified and capacities
            else 0.0,
            'complete': complete['complete'],
            'missing': complete['missing'],
            'borrowed': complete['borrowed'],
            'sine_sets': [g.id or g.test for g in sines],
        }
        if borrowed_from:
            entry['sine_borrowed_from'] = borrowed_from
        entry['status'] = product_status(entry)
        summary[product] = entry
    return summary


__all__ = ['HARD', 'PRODUCTS', 'STATUSES', 'product_status', 'summarise']
