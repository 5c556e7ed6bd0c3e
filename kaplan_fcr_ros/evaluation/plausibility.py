"""
Plausibility of recorded samples, checked where recordings are loaded for scoring (TSO CSV
files and bags alike), before any requirement is computed.

A sample is implausible when

- its frequency lies outside ``f_min_hz`` .. ``f_max_hz`` (45-55 Hz: no synchronous grid runs
  there; a logger glitch or a wrong column);
- its power lies outside the unit's range: ``[-margin, 1 + margin] * rated`` when the user
  gives the most the unit can deliver (``rated_power_mw``; not taken from a unit file, whose
  ``rated_power_mw`` is the nominal power, exceeded at heads above nominal), and in any case
  outside the band a response can reach around the recording's median power: ``median +-
  (band_capacities * (|dP_theo| + |dP_theo,N|) + 5 % of the median)`` (a response swings the
  power by about ``dP_theo``, +20 % overshoot at most, around its baseline);
- it belongs to a frozen logger (field data only; simulated power is noise-free): the power
  repeats the identical value for at least ``frozen_s`` while the frequency asks for a change
  of at least ``frozen_activation`` of the product's full activation and at least
  ``FROZEN_MIN_MW`` of power (measured up to
  ``frozen_lag_s`` before the end of the run of identical values, so a response may lag).
  A unit that ran into a limit holds its power too: when the power clearly rose (fell) into
  the repeated value, only a later fall (rise) of the demand counts, which a unit at its
  limit follows and a frozen logger does not. A recording without measurement noise (the
  median second difference of its power is 0: a simulated run exported, a coarse transducer)
  cannot tell a frozen channel from a unit in its own dead band and is not checked for it;
  a note says so.

``action`` says what happens to flagged samples: ``'reject'`` (default) makes the test not
evaluable, the reason naming each flagged sample's time and CSV line (or sample index of a
bag); ``'exclude'`` removes the flagged records and says so in the notes (a long excluded
stretch then leaves a gap that the gap rule judges). Never silently averaged in.
"""

from dataclasses import dataclass

import numpy as np

#: Full-activation frequency range per product (docs/requirements.md, the products):
#: activation ``clip((f - f0) / (f1 - f0), lo, 1)``.
ACTIVATION = {'fcr-n': (50.0, 49.9, -1.0), 'fcr-d-up': (49.9, 49.5, 0.0),
              'fcr-d-down': (50.1, 50.5, 0.0)}
ACTIONS = ('reject', 'exclude')
#: A frozen logger is judged only where the response asked for is at least this large (MW,
#: five steps of the TSOs' 0.01 MW resolution).
FROZEN_MIN_MW = 0.05


@dataclass(frozen=True)
class PlausibilitySettings:
    action: str = 'reject'
    f_min_hz: float = 45.0
    f_max_hz: float = 55.0
    rated_power_mw: float = None
    power_margin: float = 0.1
    band_capacities: float = 3.0
    frozen_s: float = 10.0
    frozen_activation: float = 0.25
    frozen_lag_s: float = 5.0
    max_listed: int = 5

    def __post_init__(self):
        from ..errors import InputError
        if self.action not in ACTIONS:
            raise InputError(f'implausible samples: action {self.action!r}, expected '
                             f'{" or ".join(ACTIONS)}')
        if self.rated_power_mw is not None and not (np.isfinite(self.rated_power_mw)
                                                    and self.rated_power_mw > 0):
            raise InputError(f'rated power {self.rated_power_mw!r} MW: expected a number > 0')


def _activation(product, f):
    f0, f1, lo = ACTIVATION.get(product, ACTIVATION['fcr-n'])
    return np.clip((f - f0) / (f1 - f0), lo, 1.0)


def _abs(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return 0.0
    return abs(x) if np.isfinite(x) else 0.0


def frequency_flags(t, f, settings=None):
    """Indices of the samples whose frequency lies outside the plausible range."""
    settings = settings or PlausibilitySettings()
    f = np.asarray(f, dtype=float)
    with np.errstate(invalid='ignore'):
        return np.flatnonzero((f < settings.f_min_hz) | (f > settings.f_max_hz))


def find_implausible(t, signals, meta, settings=None, field_data=None, notes=None):
    """
    Flags of implausible samples: list of dicts ``kind``, ``signal``, ``index`` (first
    sample), ``indices`` (all samples flagged), ``value``, ``expected``. ``notes`` (a list)
    receives what could not be checked.
    """
    settings = settings or PlausibilitySettings()
    meta = meta or {}
    t = np.asarray(t, dtype=float)
    flags = []
    f = signals.get('frequency')
    if f is not None:
        f = np.asarray(f, dtype=float)
        for i in frequency_flags(t, f, settings):
            flags.append({'kind': 'frequency outside range', 'signal': 'frequency',
                          'index': int(i), 'indices': [int(i)], 'value': float(f[i]),
                          'unit': 'Hz',
                          'expected': f'{settings.f_min_hz:g}-{settings.f_max_hz:g} Hz'})
    p = signals.get('power_mw')
    if p is None:
        return flags
    p = np.asarray(p, dtype=float)
    finite = np.isfinite(p)
    if not finite.any():
        return flags
    low, high = -np.inf, np.inf
    basis = []
    rated = settings.rated_power_mw
    if rated:
        low, high = -settings.power_margin * rated, (1 + settings.power_margin) * rated
        basis.append(f'rated {rated:g} MW')
    swing = _abs(meta.get('capacity_mw')) + _abs(meta.get('fcr_n_capacity_mw'))
    if swing > 0 and meta.get('kind') != 'replay':  # a replay may leave the tested band
        median = float(np.median(p[finite]))
        half = settings.band_capacities * swing + 0.05 * abs(median)
        low, high = max(low, median - half), min(high, median + half)
        basis.append(f'median {median:.2f} MW +- {settings.band_capacities:g} dP_theo')
    if basis:
        with np.errstate(invalid='ignore'):
            bad = np.flatnonzero((p < low) | (p > high))
        for i in bad:
            flags.append({'kind': 'power outside the unit\'s range', 'signal': 'power',
                          'index': int(i), 'indices': [int(i)], 'value': float(p[i]),
                          'unit': 'MW',
                          'expected': f'{low:.2f}-{high:.2f} MW ({", ".join(basis)})'})
    if field_data is None:
        field_data = meta.get('mode') == 'field data'
    if field_data and f is not None and len(p) > 2 and swing > 0:
        flags += _frozen(t, f, p, meta.get('product') or 'fcr-n', settings, swing,
                         notes if notes is not None else [])
    return flags


def _frozen(t, f, p, product, settings, swing, notes):
    out = []
    change = np.flatnonzero(np.diff(p) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(p)]]) - 1
    long = (t[ends] - t[starts]) >= settings.frozen_s
    if not long.any():
        return out
    # Demand in the power's direction (FCR-D down: more activation, less power).
    demand = _activation(product, f) * (-1.0 if product == 'fcr-d-down' else 1.0)
    # Without measurement noise (a simulated run exported, a transducer coarser than its
    # noise) a unit in its own dead band or backlash repeats one value as a frozen channel
    # does: judged only where most samples differ from the straight line through their
    # neighbours (a noisy power).
    curvature = np.abs(np.diff(p, 2))
    curvature = curvature[np.isfinite(curvature)]
    if not len(curvature) or float(np.median(curvature)) == 0.0:
        notes.append(f'power repeats one value for up to {np.max(t[ends] - t[starts]):.1f} s '
                     'and shows no measurement noise: not checked for a frozen logger')
        return out
    for i0, i1 in zip(starts[long], ends[long]):
        until = np.searchsorted(t, t[i1] - settings.frozen_lag_s, side='right')
        span = demand[i0:max(until, i0 + 1)]
        if not np.isfinite(span).all():
            continue
        trend = _trend(t, p, i0, swing)
        if trend > 0:    # rose into this value (a limit?): only a falling demand tells
            moved = float(np.max(np.maximum.accumulate(span) - span))
        elif trend < 0:  # fell into it: only a rising demand tells
            moved = float(np.max(span - np.minimum.accumulate(span)))
        else:
            moved = float(np.max(np.abs(span - span[0])))
        if moved >= settings.frozen_activation and moved * swing >= FROZEN_MIN_MW:
            out.append({'kind': 'frozen logger', 'signal': 'power', 'index': int(i0),
                        'indices': list(range(int(i0) + 1, int(i1) + 1)),
                        'value': float(p[i0]), 'unit': 'MW', 'until_index': int(i1),
                        'expected': f'a response: the frequency asks for {moved:.0%} of full '
                                    f'activation, the power stays at {p[i0]:.6g} MW for '
                                    f'{t[i1] - t[i0]:.1f} s'})
    return out


def _trend(t, p, i0, swing):
    """+1 / -1 when the power clearly rose / fell over the 2 s into sample ``i0``, else 0."""
    before = (t >= t[i0] - 2.0) & (t < t[i0] - 0.2)
    if not before.any():
        return 0
    delta = p[i0] - float(np.median(p[before]))
    return int(np.sign(delta)) if abs(delta) > 0.02 * swing + 0.02 else 0


def describe(flag, t, lines=None):
    """One line for a flag: what, value, time and CSV line (or sample index)."""
    i = flag['index']
    where = f'line {int(lines[i])}' if lines is not None else f'sample {i}'
    text = f't = {t[i]:.3f} s ({where})'
    if 'until_index' in flag:
        j = flag['until_index']
        until = f'line {int(lines[j])}' if lines is not None else f'sample {j}'
        text = f't = {t[i]:.3f}-{t[j]:.3f} s ({where} to {until})'
        return f'{flag["kind"]}: {text}; expected {flag["expected"]}'
    return (f'{flag["kind"]}: {flag["signal"]} {flag["value"]:.6g} {flag["unit"]} at {text}; '
            f'expected {flag["expected"]}')


def apply_plausibility(t, signals, meta, settings=None, lines=None, field_data=None):
    """
    Check a loaded recording and act on its implausible samples.

    Returns ``(t, signals, lines, notes, report)``: the (possibly reduced) data, notes naming
    each flagged sample (the first ``max_listed`` of each kind, then a count), and ``report``
    for ``meta['plausibility']``: ``action``, ``flagged`` (count of samples), ``excluded``
    and ``not_evaluable`` (the reason, when ``action`` is ``'reject'`` and samples are
    flagged; the scorer then marks the test not evaluable).
    """
    settings = settings or PlausibilitySettings()
    t = np.asarray(t, dtype=float)
    info = []
    flags = find_implausible(t, signals, meta, settings, field_data, info)
    report = {'action': settings.action, 'flagged': 0, 'excluded': 0, 'not_evaluable': None}
    if not flags:
        return t, signals, lines, info, report
    indices = sorted({i for fl in flags for i in fl['indices']} | {fl['index'] for fl in flags
                                                                 if 'until_index' not in fl})
    report['flagged'] = len(indices)
    notes, by_kind = info, {}
    for fl in flags:
        by_kind.setdefault(fl['kind'], []).append(fl)
    for kind, items in by_kind.items():
        for fl in items[:settings.max_listed]:
            notes.append('implausible: ' + describe(fl, t, lines))
        if len(items) > settings.max_listed:
            notes.append(f'implausible: {len(items) - settings.max_listed} more of kind '
                         f'{kind!r}')
    if settings.action == 'reject':
        first = describe(flags[0], t, lines)
        report['not_evaluable'] = (f'not evaluable: {len(indices)} implausible samples '
                                   f'(first: {first}); fix the log, or exclude them '
                                   '(--implausible exclude)')
        return t, signals, lines, notes, report
    keep = np.ones(len(t), dtype=bool)
    keep[indices] = False
    report['excluded'] = int((~keep).sum())
    notes.append(f'implausible: {report["excluded"]} samples excluded from scoring '
                 '(--implausible exclude)')
    out = {}
    for key, values in signals.items():
        values = np.asarray(values)
        out[key] = values[keep] if values.shape[:1] == t.shape else values
    lines = None if lines is None else np.asarray(lines)[keep]
    return t[keep], out, lines, notes, report
