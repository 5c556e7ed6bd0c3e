"""
A tuning optimizer for the governor: maximise the smallest normalised margin over a
programme's requirements by differential evolution, one population = one batch of lanes.

The objective of a parameter set is ``-(smallest margin) + LOST_PENALTY * (requirements the
starting unit passes that the set fails)``: the smallest signed, normalised margin over every
checked row of every test of the programme (results JSON ``margin``; informational rows are
left out), and a penalty that keeps the optimizer among settings that pass at least what the
start passes (Requirement 8 may pass with a reduced margin below 0, so a larger smallest
margin alone does not guarantee it). A set that cannot be scored counts as
``UNSCORED_OBJECTIVE``.

scipy's :func:`scipy.optimize.differential_evolution` runs with ``vectorized=True`` and
``updating='deferred'`` (every generation is evaluated as one call: all its sets' runs as
lanes of batched simulations), a fixed ``seed`` and the starting unit's values as ``x0`` (so
the result is never worse than the start), without the gradient polish (each evaluation is
a whole programme).
"""

import json
import math
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..unit_config import field
from .analysis import write_csv
from .compare import compare_cases, requirement_margins, smallest_margin

#: The governor settings tuned by default and their bounds: K and T_feedback of both modes.
#: K 0.1-1.0 and stability T_feedback 2-50 s are the study's tuning grid (docs/model.md);
#: performance T_feedback 0.1-5 s brackets the study's cases (0.2 s in T1/T3, 1.9 s Base).
DEFAULT_BOUNDS = {
    'governor.stability.gain': (0.1, 1.0),
    'governor.stability.feedback_time_s': (2.0, 50.0),
    'governor.performance.gain': (0.1, 1.0),
    'governor.performance.feedback_time_s': (0.1, 5.0),
}
LOST_PENALTY = 1.0
UNSCORED_OBJECTIVE = 10.0


def parse_parameters(text):
    """
    ``[(key, low, high)]`` from ``KEY,KEY=LOW:HIGH,...``; a key without bounds takes its
    default bounds (:data:`DEFAULT_BOUNDS`), which only the defaults have.
    """
    items = [t.strip() for t in (text or ','.join(DEFAULT_BOUNDS)).split(',') if t.strip()]
    if not items:
        raise InputError(f'--parameters {text!r}: expected KEY or KEY=LOW:HIGH, comma-separated')
    out = []
    for item in items:
        key, sep, bounds = item.partition('=')
        key = key.strip()
        spec = field(key)
        if spec.kind is not float:
            raise InputError(f'--parameters {key}: is not a number, cannot be tuned')
        if sep:
            low, colon, high = bounds.partition(':')
            try:
                low, high = float(low), float(high)
            except ValueError:
                low = high = math.nan
            if not colon or not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise InputError(f'--parameters {item!r}: expected KEY=LOW:HIGH with finite '
                                 'LOW < HIGH')
        elif key in DEFAULT_BOUNDS:
            low, high = DEFAULT_BOUNDS[key]
        else:
            raise InputError(f'--parameters {key}: no default bounds (defaults exist for '
                             f'{", ".join(DEFAULT_BOUNDS)}); give them as {key}=LOW:HIGH')
        if low < spec.minimum or high > spec.maximum:
            raise InputError(f'--parameters {key}: bounds {low:g}..{high:g} leave the allowed '
                             f'range [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}')
        if key in [k for k, _l, _h in out]:
            raise InputError(f'--parameters: {key} given twice')
        out.append((key, low, high))
    return out


def _score_sets(unit, sets, entries, edition, settings):
    """
    Results documents (``tests``, ``summary``) of a programme's ``entries`` for every override
    set, without bags: the study engine's :func:`~kaplan_fcr_ros.study.evaluate.evaluate_sets`
    (every run of every set as lanes of batched simulations, scored as ``prequal`` scores).
    """
    from .evaluate import evaluate_sets
    _rows, documents = evaluate_sets(unit, sets, entries, edition, keep_results=True,
                                     settings=settings)
    return documents


def objective(document, start_passes=()):
    """The value minimised for one set (see the module docstring); lower is better."""
    margin = smallest_margin(document)
    if margin is None:
        return UNSCORED_OBJECTIVE
    verdicts = requirement_margins(document)
    lost = sum(1 for key in start_passes if not verdicts.get(key, (None, False))[1])
    return -margin + LOST_PENALTY * lost


def passed_requirements(document):
    """``{(product, requirement)}`` of the requirements every row of which passed."""
    return {key for key, (_m, passed) in requirement_margins(document).items() if passed}


def tune(unit, programme=None, parameters=None, edition=None, settings=None, out='tune',
         seed=1, maxiter=10, popsize=6, progress=True):
    """
    Tune ``parameters`` of ``unit`` for ``programme``; writes to ``out``: ``tuned_unit.yaml``
    (a complete unit file), the comparison start vs tuned (``compare.csv``,
    ``compare.html``, both programmes' ``results.json`` under ``cases/``), every evaluated
    set (``history.csv``) and ``tune.json``.

    ``parameters``: ``[(key, low, high)]`` (:func:`parse_parameters`; default the four of
    :data:`DEFAULT_BOUNDS`). ``popsize`` is scipy's multiplier: a generation has
    ``popsize * len(parameters)`` sets. Returns the ``tune.json`` document.
    """
    from scipy.optimize import differential_evolution

    from ..prequal.programme import load_programme
    from ..signals.editions import DEFAULT_EDITION
    from ..unit_config import UnitConfig
    from .compare import format_table

    edition = str(edition or DEFAULT_EDITION)
    parameters = parameters or parse_parameters(None)
    keys = [k for k, _l, _h in parameters]
    bounds = [(low, high) for _k, low, high in parameters]
    name, entries = load_programme(programme)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    say = (lambda text: print(f'tune {name}: {text}', flush=True)) if progress else \
        (lambda text: None)
    start = [float(unit.get(k)) for k in keys]
    x0 = [min(max(v, low), high) for v, (low, high) in zip(start, bounds)]
    start_doc = _score_sets(unit, [{}], entries, edition, settings)[0]
    start_passes = passed_requirements(start_doc)
    history = []

    def evaluate(x):
        x = np.atleast_2d(np.asarray(x, dtype=float).T).T  # (parameters, sets)
        sets = [dict(zip(keys, map(float, x[:, j]))) for j in range(x.shape[1])]
        known = {tuple(start): start_doc}  # x0 (the start) is scored once, not twice
        todo = list({tuple(s.values()): s for s in sets
                     if tuple(s.values()) not in known}.values())
        for s, d in zip(todo, _score_sets(unit, todo, entries, edition, settings)):
            known[tuple(s.values())] = d
        documents = [known[tuple(s.values())] for s in sets]
        values = np.array([objective(d, start_passes) for d in documents])
        for overrides, document, value in zip(sets, documents, values):
            history.append(dict(overrides, evaluation=len(history) + 1,
                                smallest_margin=smallest_margin(document), objective=value))
        best = min(h['objective'] for h in history)
        say(f'{len(history)} sets evaluated, best smallest margin so far {-best:+.4f}, '
            f'{time.monotonic() - started:.0f} s')
        return values

    say(f'{len(keys)} parameters, {popsize * len(keys)} sets per generation, at most '
        f'{maxiter} generations; start: smallest margin {smallest_margin(start_doc):+.4f}')
    result = differential_evolution(
        evaluate, bounds, seed=seed, maxiter=maxiter, popsize=popsize, tol=0.0,
        vectorized=True, updating='deferred', polish=False, x0=x0, init='latinhypercube')
    best = {k: float(v) for k, v in zip(keys, result.x)}
    tuned = unit.with_overrides(dict(best, **{'unit.name': f'{unit.get("unit.name")}_tuned'}))
    path = out / 'tuned_unit.yaml'
    path.write_text(f'# tuned by kaplan-fcr tune: programme {name}, edition {edition}, '
                    f'{", ".join(keys)}\n' + tuned.to_yaml())
    write_csv(out / 'history.csv', history,
              ['evaluation'] + keys + ['smallest_margin', 'objective'])
    # The comparison runs both units as prequal does, the tuned one loaded from its file.
    comparison = compare_cases(['start', 'tuned'], programme, edition, settings, out,
                               progress=False, units=[unit, UnitConfig.load(path)])
    docs = comparison['documents']
    lost = sorted(passed_requirements(docs['start']) - passed_requirements(docs['tuned']))
    document = {
        'programme': name, 'edition': edition,
        't_fme_s': settings.applied_t_fme_s if settings else 1.0,
        'parameters': [{'key': k, 'low': lo, 'high': hi, 'start': s, 'tuned': best[k]}
                       for (k, lo, hi), s in zip(parameters, start)],
        'smallest_margin': {'start': smallest_margin(docs['start']),
                            'tuned': smallest_margin(docs['tuned'])},
        'lost_requirements': [list(k) for k in lost],
        'optimizer': {'method': 'scipy.optimize.differential_evolution', 'seed': seed,
                      'maxiter': maxiter, 'popsize': popsize, 'generations': int(result.nit),
                      'evaluations': len(history), 'message': str(result.message)},
        'tuned_unit': str(path), 'wall_time_s': round(time.monotonic() - started, 1),
    }
    (out / 'tune.json').write_text(json.dumps(document, indent=1))
    document['table'] = format_table(comparison['rows'], comparison['labels'])
    return document
