"""
Run a prequalification programme (``config/programmes/*.yaml``): every test as one lane of
one in-process batch, one bag per run, every requirement scored, and a summary per product
and direction with reduction factors and prequalified capacity.
"""

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

from ..bag.writer import write_run
from ..evaluation.score import score_run, score_sine_group
from ..evaluation.settings import EvaluationSettings
from ..signals.catalog import parse_test
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..sim.runner import make_request, simulate
from ..unit_config import PACKAGE_ROOT, UnitConfig

DEFAULT_PROGRAMME = PACKAGE_ROOT / 'config' / 'programmes' / 'study.yaml'
ENTRY_KEYS = {'id', 'test', 'load', 'droop_level', 'initial_gv', 'droop', 'fcr_n_droop',
              'endurance', 'periods', 'note'}
#: Requirements without a reduction factor: failing one fails the product. docs/requirements.md
#: names 4, 8 and 10; 12, 13 and the drop-back rule have none either. 1b (the combination test,
#: filed under Requirement 1) is reduced by K_red,ss like Requirement 1 (evaluation/ramp.py).
HARD = ('4', '8', '10', '12', '13', 'drop-back')


def load_programme(path=None):
    """Load and check a programme file; returns ``(name, entries)``."""
    path = Path(path or DEFAULT_PROGRAMME)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'programme {path}: cannot be read ({exc})') from None
    if not isinstance(data, dict) or not isinstance(data.get('tests'), list):
        raise ValueError(f'programme {path}: expected a mapping with a list under "tests"')
    entries = []
    for i, entry in enumerate(data['tests']):
        where = f'programme {path}, test {i + 1}'
        unknown = set(entry) - ENTRY_KEYS
        if unknown:
            raise ValueError(f'{where}: unknown key(s) {", ".join(sorted(unknown))} '
                             f'(expected {", ".join(sorted(ENTRY_KEYS))})')
        for key in ('test', 'initial_gv', 'droop'):
            if key not in entry:
                raise ValueError(f'{where}: missing {key}')
        name = str(entry['test'])
        if name.endswith('-sine'):
            if not entry.get('periods'):
                raise ValueError(f'{where}: {name} needs a list of periods (s)')
            for period in entry['periods']:
                parse_test(f'{name}:{period}')
        else:
            parse_test(name)
        entries.append(dict(entry, id=str(entry.get('id', i + 1))))
    return str(data.get('name', path.stem)), entries


def build_requests(entries, unit, edition):
    """``[(entry, request)]``, one per run (a sine entry gives one per period)."""
    out = []
    for entry in entries:
        tests = ([f'{entry["test"]}:{p}' for p in entry['periods']]
                 if entry['test'].endswith('-sine') else [entry['test']])
        for test in tests:
            out.append((entry, make_request(test, float(entry['initial_gv']),
                                            float(entry['droop']), entry.get('fcr_n_droop'),
                                            unit, edition, bool(entry.get('endurance')))))
    return out


_TO_WRITE = []


def _write(i):
    path, result, score = _TO_WRITE[i]
    write_run(path, result, results=score)
    return str(path)


def _write_bags(jobs, workers):
    """Write bags, in parallel worker processes (forked, sharing the results) when possible."""
    global _TO_WRITE
    _TO_WRITE = jobs
    try:
        if workers > 1 and 'fork' in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context('fork')
            with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                return list(pool.map(_write, range(len(jobs))))
        return [_write(i) for i in range(len(jobs))]
    finally:
        _TO_WRITE = []


def summarise(tests, sine_groups, edition):
    """Per product and direction: requirement verdicts, reduction factors, capacity."""
    data = load_edition(edition)
    red = data['limits']['reduction']
    summary = {}
    for product, direction in (('fcr-n', 'both'), ('fcr-d-up', 'up'), ('fcr-d-down', 'down')):
        own = [t for t in tests if t.product == product and t.test.endswith(('step', 'ramp'))]
        sines = [g for g in sine_groups if g.product == product or
                 (product.startswith('fcr-d') and g.product.startswith('fcr-d'))]
        if not own and not sines:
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
        prequalified = (not hard_failed and not not_evaluable and not not_evaluated
                        and k_red_ss is not None and k_red_dyn is not None
                        and k_red_ss >= limits['min'])
        capacities = [p['capacity_mw'] for p in points if p['capacity_mw'] is not None]
        summary[product] = {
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
        }
    return summary


def run_programme(programme=None, unit=None, edition=DEFAULT_EDITION, out='prequal',
                  settings=None, workers=2, progress=True):
    """
    Run, record, score and summarise a whole programme.

    Returns the results document (also written to ``out/results.json``); bags go to
    ``out/bags/``.
    """
    started = time.monotonic()
    settings = settings or EvaluationSettings()
    unit = unit or UnitConfig.load()
    name, entries = load_programme(programme)
    out = Path(out)
    bags = out / 'bags'
    if bags.exists() and any(bags.iterdir()):
        raise ValueError(f'--out {out}: already holds bags; choose a new directory')
    pairs = build_requests(entries, unit, edition)
    results = simulate([r for _e, r in pairs], progress=progress,
                       label=f'{name}: {len(pairs)} runs')
    simulated = time.monotonic() - started
    scored, jobs, by_group = [], [], {}
    for (entry, request), result in zip(pairs, results):
        score = score_run(result.t, result.signals, result.metadata, settings, edition)
        score.programme_id = entry['id']
        path = bags / f'{entry["id"]}_{request.test.name.replace(":", "_")}'
        jobs.append((path, result, score.to_dict()))
        if request.test.kind == 'sine':
            by_group.setdefault(entry['id'], []).append(
                (result.t, result.signals, result.metadata))
        scored.append((entry, request, result, score))
    sine_groups = []
    for gid, items in by_group.items():
        group = score_sine_group(items, settings, edition)
        group.programme_id = gid
        sine_groups.append(group)
    paths = _write_bags(jobs, workers)
    for group in sine_groups:
        group.bags = [p for (e, r, _res, _s), p in zip(scored, paths)
                      if r.test.kind == 'sine' and e['id'] == group.programme_id]
    tests = [s for _e, r, _res, s in scored if r.test.kind != 'sine']
    summary = summarise(tests, sine_groups, edition)
    document = {
        'programme': name, 'edition': str(edition), 'unit': unit.to_dict(),
        'unit_source': unit.source, 'settings': settings.to_dict(),
        'tests': [dict(s.to_dict(), id=s.programme_id, bag=p) for (_e, r, _res, s), p
                  in zip(scored, paths) if r.test.kind != 'sine'] +
                 [dict(g.to_dict(), id=g.programme_id, bags=g.bags) for g in sine_groups],
        'summary': summary,
        'timing_s': {'simulation': round(simulated, 1),
                     'total': round(time.monotonic() - started, 1)},
    }
    from .diagnosis import diagnose
    document['diagnosis'] = diagnose(document, {
        s.programme_id: {'t': res.t, 'gv': res.signals.get('gv_position'), 'info': s.info}
        for _e, r, res, s in scored if r.test.kind != 'sine'})
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.json').write_text(json.dumps(document, indent=1))
    return document, scored, sine_groups
