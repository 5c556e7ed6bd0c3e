"""
Why a unit fails, and what would help: computed from a results document (``prequal`` or a
scored campaign), never from a model of the unit it does not have.

Per product (the summary's products):

- ``failures``: every failing row with its test, direction, quantity, value, limit, unit and
  signed margin (positive passes), and every test that could not be scored;
- ``capacity``: what can still be claimed with the reduction factors, and where no factor in
  the allowed range passes, the factor that would be needed;
- ``hints``: what the data point to, each a sentence with the numbers it rests on (e.g. the
  steady-state shortfall converted to guide-vane travel and compared with the unit's GV dead
  band + backlash, the period that limits the stability margin, whether the guide vanes ran at
  their rate limit during the activation).

Signs: values are those of the results (a downward power change is negative in the
steady-state rows; ramp activation quantities are measured in the test's direction); the
texts speak of magnitudes in percent of ``|dP_theo|`` with the direction named.
"""

import numpy as np

from ..kinds import names_a_set, names_a_single_test
from ..model.unit import FULL_BAND_HZ, gv_travel_pu
from ..signals.editions import load_edition
from ..sim.spec import product_droop
from .completeness import sine_sets_for

#: Band widths of the products (Hz): the model's (kept importable under this name).
BAND_HZ = FULL_BAND_HZ
#: Guide-vane speed counted as "at the rate limit" (fraction of the limit).
RATE_LIMIT_FRACTION = 0.95


def _g(x, digits=4):
    if x is None:
        return 'n/a'
    if isinstance(x, (list, tuple)):
        return '[' + ', '.join(_g(v, digits) for v in x) + ']'
    if isinstance(x, float):
        return f'{x:.{digits}g}'
    return str(x)


def _pct(x, digits=1):
    return f'{100 * x:.{digits}f} %'


def _tests_of(document, product):
    """The step/ramp tests and sine sets that count for ``product``: the summary's rule
    (its own sine set, or the one the edition lets it borrow:
    :func:`~kaplan_fcr_ros.core.completeness.sine_sets_for`)."""
    own, sets = [], []
    for t in document['tests']:
        if names_a_set(t['test']) or t.get('sine'):
            sets.append(t)
        elif t['product'] == product and names_a_single_test(t['test']):
            own.append(t)
    sines, _borrowed = sine_sets_for(product, sets, document['edition'])
    return own, sines


def _direction(test, row):
    if row['quantity'].endswith('_up'):
        return 'up'
    if row['quantity'].endswith('_down'):
        return 'down'
    return test.get('direction') or ('both' if test['product'] == 'fcr-n' else '')


def _limit_text(row):
    limit, value = row['limit'], row['value']
    if isinstance(limit, list):
        return f'{_g(limit[0])} .. {_g(limit[1])}'
    if row.get('bound') in ('>=', '<=', '>'):  # said by the row (documents of before: guessed)
        return f'{row["bound"]} {_g(limit)}'
    if limit is None or value is None:
        return _g(limit)
    return f'>= {_g(limit)}' if value < limit else f'<= {_g(limit)}'


def margin_basis(row):
    """What a result row's ``margin`` is a fraction of: dP_theo, |1/D| (Req 9) or the limit."""
    if row['requirement'] == '9':
        return '|1/D|'
    return 'dP_theo' if row['unit'] == 'MW' else 'the limit'


def failure(test, row):
    """One failing row as a record with a sentence."""
    direction = _direction(test, row)
    basis = margin_basis(row)
    margin = row.get('margin')
    unit = f' {row["unit"]}' if row['unit'] else ''
    text = (f'Requirement {row["requirement"]}: test {test.get("id", "?")} {test["test"]}'
            f'{", " + direction if direction else ""}: {row["quantity"]} = {_g(row["value"])}'
            f'{unit}, limit {_limit_text(row)}{unit}')
    if margin is not None:
        text += f', margin {100 * margin:+.1f} % of {basis}'
    if row.get('note'):
        text += f' ({row["note"]})'
    return {'requirement': row['requirement'], 'test': test['test'], 'id': test.get('id'),
            'direction': direction, 'quantity': row['quantity'], 'value': row['value'],
            'limit': row['limit'], 'bound': row.get('bound'), 'unit': row['unit'],
            'margin': margin, 'margin_basis': basis, 'text': text}


def failures(document, product):
    own, sines = _tests_of(document, product)
    out, not_evaluable = [], []
    for test in own + sines:
        if not test['evaluable']:
            not_evaluable.append({'test': test['test'], 'id': test.get('id'),
                                  'text': f'test {test.get("id", "?")} {test["test"]} could '
                                          'not be scored: ' + '; '.join(test['notes'])})
        for row in test['results']:
            if row['passed'] is False:
                out.append(failure(test, row))
    return out, not_evaluable


# --- what a reduction factor would need ------------------------------------------------------

def _needed_k(row):
    """``(k_low, k_high)``: the factors on dP_theo with which this row would pass."""
    v, limit = row['value'], row['limit']
    if v is None or limit is None:
        return None
    if isinstance(limit, list):
        small, big = sorted((abs(limit[0]), abs(limit[1])))
        return (abs(v) / big, abs(v) / small) if small > 0 else None
    if row['requirement'] in ('2', '3') and limit > 0:
        return (0.0, v / limit)
    return None


def capacity(summary, document, fails):
    """What can be claimed, and why not more."""
    red = load_edition(document['edition'])['limits']['reduction']
    product = summary['product']
    k_min = red['fcr-n' if product == 'fcr-n' else 'fcr-d']['min']
    texts = []
    claimable = [p for p in summary['points'] if p.get('capacity_mw') is not None]
    if summary['prequalified']:
        texts.append(f'prequalified capacity {summary["prequalified_capacity_mw"]:.2f} MW '
                     f'(smallest over {len(summary["points"])} tested point(s) of '
                     'min(K_red,ss, K_red,dyn) x |dP_theo|)')
    for name, reqs, key in (('K_red,ss', ('1', '1b'), 'k_red_ss'),  # 1b reduces as 1
                            ('K_red,dyn', ('2', '3', '9'), 'k_red_dyn')):
        if summary.get(key) is not None:
            continue
        rows = [f for f in fails if f['requirement'] in reqs]
        needs = []
        for f in rows:
            row = {'requirement': f['requirement'], 'value': f['value'], 'limit': f['limit']}
            k = _needed_k(row)
            if k is None:
                continue
            low, high = k
            where = f'test {f["id"]} {f["direction"]}'.strip()
            if high < k_min:
                needs.append(f'{where} would need K <= {high:.3f}')
            elif low > 1:
                needs.append(f'{where} delivers more than allowed: it would need K >= '
                             f'{low:.3f}, above 1; a reduction cannot help')
        # Name the requirements of this factor that failed (1b shares K_red,ss with 1).
        named = [q for q in reqs if any(f['requirement'] == q for f in rows)] or list(reqs)
        text = (f'no {name} in [{k_min:g}, 1] makes Requirement{"s" if len(named) > 1 else ""}'
                f' {", ".join(named)} pass')
        if needs:
            text += ' (' + '; '.join(needs) + ')'
        texts.append(text)
    if summary.get('complete') is False:
        texts.append(f'the test set is incomplete ({len(summary.get("missing") or [])} '
                     'required test(s) missing): no capacity can be prequalified until they '
                     'are run')
    if not summary['prequalified']:
        if claimable:
            values = [p['capacity_mw'] for p in claimable]
            texts.append('with the reduction factors found, the tested points would give '
                         + ', '.join(f'{p["capacity_mw"]:.2f} MW ({p["test"]}, K_red '
                                     f'{p["k_red"]:.3f})' for p in claimable)
                         + f'; the smallest is {min(values):.2f} MW')
        elif summary['points']:
            texts.append('no tested point can be claimed with a reduction factor in range')
        else:
            texts.append('no step or ramp test scored: no operating point to claim a capacity '
                         'at')
        hard = summary.get('failed_without_reduction') or []
        if hard:
            texts.append(f'Requirement{"s" if len(hard) > 1 else ""} {", ".join(hard)} '
                         f'fail{"" if len(hard) > 1 else "s"} and '
                         f'{"have" if len(hard) > 1 else "has"} no reduction factor: no '
                         'capacity can be claimed until '
                         f'{"they pass" if len(hard) > 1 else "it passes"}')
        if summary.get('not_evaluable'):
            texts.append('not evaluable: ' + ', '.join(summary['not_evaluable']) +
                         ' (every test must be scored to prequalify)')
    return {'claimable_mw': summary['prequalified_capacity_mw'] if summary['prequalified']
            else (min(p['capacity_mw'] for p in claimable) if claimable else 0.0),
            'prequalified': summary['prequalified'], 'text': '; '.join(texts)}


# --- hints -----------------------------------------------------------------------------------

def _unit(document):
    unit = document.get('unit')
    return unit if isinstance(unit, dict) and 'guide_vane_servo' in unit else None


def _tested_droop(test):
    return product_droop(test['product'], test.get('operating_point'))


def _steady_state_hints(document, own):
    """
    Requirement 1 shortfalls: the part common to both directions (converted to guide-vane
    travel at the tested droop and compared with the unit's GV dead band + backlash) and, for
    steps, the up/down asymmetry (compared with the curvature of the unit's cam at Y0).
    """
    unit = _unit(document)
    hints = []
    for test in own:
        rows = [r for r in test['results'] if r['requirement'] == '1' and
                r['value'] is not None and isinstance(r['limit'], list)]
        if not rows or all(r['passed'] for r in rows) or not test.get('capacity_mw'):
            continue
        d = abs(test['capacity_mw'])
        delivered = {_direction(test, r): abs(r['value']) / d for r in rows}
        droop = _tested_droop(test)
        name = f'test {test.get("id", "?")} {test["test"]}'
        text = (f'{name}{f" at {100 * droop:.3g} % droop" if droop else ""} delivers '
                + ', '.join(f'{k} {_pct(v)}' for k, v in delivered.items()) +
                ' of |dP_theo|')
        common = 1 - float(np.mean(list(delivered.values())))
        if len(delivered) == 2:
            half = (delivered['up'] - delivered['down']) / 2
            if abs(half) > 0.01:
                text += '; ' + _asymmetry(document, test, half, droop)
        if common > 0.005 and droop:
            travel = gv_travel_pu(test['product'], droop)
            gv = common * travel
            both = ' in both directions' if len(delivered) == 2 else ''
            text += (f'; a steady-state shortfall of {_pct(common)}{both} is {gv:.4f} pu of '
                     f'guide-vane travel (the full band is {travel:.4f} pu at this droop)')
            if unit:
                servo = unit['guide_vane_servo']
                dbbl = servo['dead_band_pu'] + servo['backlash_pu']
                ratio = gv / dbbl if dbbl > 0 else np.inf
                if 0.5 <= ratio <= 2.0:
                    text += (f', the size of the unit\'s GV dead band + backlash ({dbbl:.4f} '
                             f'pu, {ratio:.1f} x): compensating them, or a lower droop (more '
                             'travel per Hz), would help')
                elif ratio < 0.5:
                    text += (f', less than half the unit\'s GV dead band + backlash '
                             f'({dbbl:.4f} pu)')
                else:
                    text += (f', {ratio:.1f} x the unit\'s GV dead band + backlash '
                             f'({dbbl:.4f} pu): more than the servo explains; check dP_theo '
                             '(operating point, head, characteristic) and the governor\'s '
                             'steady-state gain')
            else:
                text += '; compare it with the unit\'s GV dead band + backlash'
        elif common < -0.005:
            text += (f'; {_pct(-common)} more than |dP_theo| on average: dP_theo may be '
                     'underestimated (operating point, head, characteristic)')
        hints.append(text)
    return hints


def _asymmetry(document, test, half, droop):
    """Up and down differ: compare with the curvature of the unit's cam around Y0."""
    text = f'asymmetric by +/-{_pct(abs(half))} ({"up" if half > 0 else "down"} larger)'
    y0 = (test.get('operating_point') or {}).get('load_gv')
    if not _unit(document) or not y0 or not droop:
        return text + ', as a curved P(Y) around Y0 gives'
    try:
        from ..model.unit import UnitModel
        from ..unit_config import UnitConfig
        source = document.get('unit_source')
        config = UnitConfig.load(source) if source and source != 'defaults' \
            else UnitConfig()
        if config.to_dict() != document['unit']:
            config = UnitConfig(document['unit'], config.base_dir, config.source)
        model = UnitModel(config)
        cap_up, cap_down = model.cam_steps_mw(y0, gv_travel_pu(test['product'], droop))
    except (ValueError, OSError):
        return text
    cam = (cap_up - cap_down) / (cap_up + cap_down)
    verdict = ('the curvature of P(Y) explains it (capacity.fcr_n_method: min, or another Y0,'
               ' avoids it)' if abs(cam - half) <= max(0.01, 0.3 * abs(half))
               else 'the cam explains only part of it')
    return (text + f'; the unit\'s cam around Y0 = {y0:g} gives +/-{_pct(abs(cam))} '
            f'({"up" if cam > 0 else "down"} larger): {verdict}')


def _activation_hints(document, own, series):
    unit = _unit(document)
    act = load_edition(document['edition'])['limits']['fcr_d_activation']
    hints = []
    for test in own:
        rows = {r['requirement']: r for r in test['results'] if r['requirement'] in ('2', '3')}
        failing = [r for r in rows.values() if r['passed'] is False]
        if not failing or not test.get('capacity_mw'):
            continue
        d = abs(test['capacity_mw'])
        parts = []
        if '2' in rows and rows['2']['value'] is not None:
            parts.append(f'dP_{act["at_s"]:g}s reaches {_pct(rows["2"]["value"] / d)} of '
                         f'|dP_theo| ({_pct(act["power_fraction"], 0)} required)')
        if '3' in rows and rows['3']['value'] is not None:
            parts.append(f'E_{act["at_s"]:g}s is {rows["3"]["value"] / d:.2f} s x |dP_theo| '
                         f'({act["energy_s"]:g} s required)')
        text = (f'activation too slow in test {test.get("id", "?")} {test["test"]}: '
                + ', '.join(parts))
        gv = _gv_during_activation(test, series.get(test.get('id')), act['at_s'])
        if gv:
            rate, moving, at_limit_s = gv['rate_max'], gv['delay_s'], None
            text += f'; the guide vanes start moving {moving:.1f} s after the ramp' \
                if moving is not None else '; the guide vanes do not move'
            if unit and rate is not None:
                key = 'rate_open_pu_s' if test['direction'] == 'up' else 'rate_close_pu_s'
                limit = unit['guide_vane_servo'][key]
                at_limit_s = gv['time_above'](RATE_LIMIT_FRACTION * limit)
                if rate >= RATE_LIMIT_FRACTION * limit:
                    text += (f' and reach the GV rate limit ({rate:.4f} of {limit:g} pu/s, '
                             f'{at_limit_s:.1f} s at the limit): a faster GV servo would help')
                else:
                    text += (f' at up to {rate:.4f} pu/s, below the GV rate limit ({limit:g} '
                             'pu/s): the governor\'s gain and the servo time constant, not '
                             'the rate limit, set the speed')
            elif rate is not None:
                text += f', at up to {rate:.4f} pu/s (compare with the GV servo\'s rate limit)'
        hints.append(text)
    return hints


def _gv_during_activation(test, data, at_s):
    """Guide-vane delay and speed in the activation window (ramp 5 start to + at_s)."""
    if not data or data.get('gv') is None or 't_activation' not in (data.get('info') or {}):
        return None
    t, gv = np.asarray(data['t']), np.asarray(data['gv'], dtype=float)
    t0 = data['info']['t_activation']
    mask = (t >= t0) & (t <= t0 + at_s)
    if mask.sum() < 3 or not np.isfinite(gv[mask]).all():
        return None
    tt, g = t[mask], gv[mask]
    moved = np.flatnonzero(np.abs(g - g[0]) > 1e-3)
    rate = np.abs(np.diff(g) / np.diff(tt))
    dt = np.diff(tt)
    return {'rate_max': float(rate.max()),
            'delay_s': float(tt[moved[0]] - t0) if len(moved) else None,
            'time_above': lambda level: float(dt[rate >= level].sum())}


def _nearest(rows, period):
    periods = np.array([r['period_s'] for r in rows])
    return rows[int(np.argmin(np.abs(np.log(periods / period))))]


def _sine_hints(document, sines):
    from ..evaluation.sine import _cases, interpolate_response, stability
    data = load_edition(document['edition'])
    points = int((document.get('settings') or {}).get('nyquist_points', 2000))
    hints = []
    for test in sines:
        rows = test.get('sine') or []
        results = {(r['requirement'], r['quantity']): r for r in test['results']}
        r8 = results.get(('8', 'stability_margin'))
        if r8 and r8['passed'] is False and len(rows) >= 2:
            F = [complex(*r['F']) for r in rows]
            w, Fi = interpolate_response([r['period_s'] for r in rows], F, points)
            case = _cases(data['power_system'], test['product'])[0]
            margin, right, g0 = stability(w, Fi, case)
            period = float(2 * np.pi / w[int(np.argmin(np.abs(1 + g0)))])
            near = _nearest(rows, period)
            hints.append(
                f'{test["product"]} stability margin R = {margin:.3f} (limit '
                f'{_g(r8["limit"])}) limited at the {near["period_s"]:g} s period (minimum of '
                f'|1 + G0| at {period:.1f} s; tested {near["period_s"]:g} s: |F| = '
                f'{near["gain_normalized"]:.3f}, phase {near["phase_deg"]:.1f} deg)'
                + ('' if right else '; the Nyquist curve passes left of -1') +
                ': less gain or less phase lag around that period would help')
        r9 = results.get(('9', 'performance_margin'))
        worst = results.get(('9', 'performance_worst_period_s'))
        if r9 and r9['passed'] is False and worst and worst['value'] and rows:
            near = _nearest(rows, worst['value'])
            hints.append(
                f'{test["product"]} disturbance suppression (Requirement 9) limited at the '
                f'{worst["value"]:.1f} s period (margin {r9["value"]:+.3f}; nearest tested '
                f'{near["period_s"]:g} s: |F| = {near["gain_normalized"]:.3f}, phase '
                f'{near["phase_deg"]:.1f} deg): more gain or less lag there would help')
        r10 = results.get(('10', 'linearity'))
        if r10 and r10['passed'] is False and rows:
            bad = max(rows, key=lambda r: r['linearity'])
            hints.append(
                f'{test["product"]} linearity {bad["linearity"]:.3f} (limit {_g(r10["limit"])})'
                f' at the {bad["period_s"]:g} s period: the power is far from a sine there '
                f'(amplitude {bad["amplitude_mw"]:.3f} MW); dead band and backlash weigh most '
                'at small amplitudes')
    return hints


def _other_hints(document, own):
    tolerance = (document.get('settings') or {}).get('drop_back_tolerance', 0.01)
    at_s = load_edition(document['edition'])['limits']['fcr_d_activation']['at_s']
    hints = []
    for test in own:
        d = abs(test.get('capacity_mw') or 0) or None
        for r in test['results']:
            if r['passed'] is not False or r['value'] is None:
                continue
            req, name = r['requirement'], f'test {test.get("id", "?")} {test["test"]}'
            if req == '4' and r['quantity'] == 'E_overshoot' and r['limit']:
                hints.append(f'deactivation overshoot in {name}: E_overshoot {r["value"]:.1f} '
                             f'MWs is {r["value"] / r["limit"]:.2f} x the limit '
                             f'{r["limit"]:.1f} MWs: the power swings past its level after the '
                             'frequency recovers (slow feedback or too little damping)')
            elif req == '1b' and d and isinstance(r['limit'], list):
                small, big = sorted((abs(r['limit'][0]), abs(r['limit'][1])))
                hints.append(f'combination ({r["quantity"]}) in {name}: |dP| = '
                             f'{abs(r["value"]):.3f} MW, allowed {small:.3f} .. {big:.3f} MW')
            elif req == 'drop-back' and d:
                drop = (r['limit'] - r['value']) / d + tolerance
                hints.append(f'{name}: power drops back {_pct(drop)} of |dP_theo| after '
                             f'{at_s:g} s ({_pct(tolerance)} tolerated): overshoot of the '
                             'activation, or a mode shift that releases too early')
            elif req == '12':
                hints.append(f'{name}: only {_pct(r["value"])} of the peak activation is '
                             'retained at the end of the ramp-3 hold: the response decays')
    return hints


def diagnose(document, series=None):
    """Per product: ``failures``, ``not_evaluable``, ``capacity``, ``hints``."""
    series = series or {}
    out = {}
    for product, summary in document['summary'].items():
        own, sines = _tests_of(document, product)
        fails, not_eval = failures(document, product)
        hints = (_steady_state_hints(document, own) + _activation_hints(document, own, series)
                 + _other_hints(document, own) + _sine_hints(document, sines))
        out[product] = {'failures': fails, 'not_evaluable': not_eval,
                        'capacity': capacity(summary, document, fails), 'hints': hints}
    return out


def _k(value, k_min):
    return f'{value:.3f}' if value is not None else f'none in [{k_min:g}, 1]'


def sine_lines(test):
    """Gain and phase of ``F(jw)`` per tested period of a sine result."""
    lines = [f'{test["test"]} gain and phase of F(jw) per period:'] if test.get('sine') else []
    for r in test.get('sine') or []:
        lines.append(f'  {r["period_s"]:>6g} s  |F| {r["gain_normalized"]:7.3f}  phase '
                     f'{r["phase_deg"]:8.1f} deg  amplitude {r["amplitude_mw"]:.3f} MW'
                     f'  linearity {r["linearity"]:.3f}')
    return lines


def summary_lines(document, sines=True):
    """
    The console summary: per product the verdict, then each failure, capacity and hints;
    with ``sines``, gain and phase per period of every sine result.
    """
    red = load_edition(document['edition'])['limits']['reduction']
    diagnosis = document.get('diagnosis') or diagnose(document)
    lines = []
    for product, s in document['summary'].items():
        k_min = red['fcr-n' if product == 'fcr-n' else 'fcr-d']['min']
        failed = [r for r, ok in s['requirements'].items() if not ok]
        lines.append(f'{product:<11} prequalified: {"yes" if s["prequalified"] else "no ":<4} '
                     f'capacity {s["prequalified_capacity_mw"]:6.2f} MW  K_red,ss '
                     f'{_k(s["k_red_ss"], k_min)}  K_red,dyn {_k(s["k_red_dyn"], k_min)}  '
                     f'failing: {", ".join(failed) or "none"}'
                     + (' (reduced by K_red, within its allowed range)'
                        if failed and s['prequalified'] else '')
                     + (f'  status: {s["status"]}' if s.get('status') else ''))
        for m in s.get('missing') or []:
            lines.append(f'  MISSING {m["text"]}')
        for b in s.get('borrowed') or []:
            lines.append(f'  BORROWED {b["text"]}')
        d = diagnosis.get(product) or {}
        for f in d.get('failures', []):
            lines.append(f'  FAIL {f["text"]}')
        for n in d.get('not_evaluable', []):
            lines.append(f'  NOT EVALUABLE {n["text"]}')
        if d.get('capacity') and not s['prequalified']:
            lines.append(f'  capacity: {d["capacity"]["text"]}')
        for h in d.get('hints', []):
            lines.append(f'  hint: {h}')
    if sines:
        for test in document['tests']:
            lines += sine_lines(test)
    return lines
