"""
The in-process loop: injector -> governor -> plant at 100 Hz, for one lane or a batch.

Tick ``k`` (time ``k * 10 ms``) follows the node graph's lockstep exactly
(docs/architecture.md): the injector emits ``f_k``; the governor answers with ``Y*_k`` using
the latest plant feedback it holds (the plant outputs of tick ``k - 1``, none at tick 0, where
the governor starts from its own steady state); the plant publishes
its outputs of tick ``k`` (Moore form: from state only) and then advances with ``Y*_k``.
Every run starts in steady state at its first frequency sample (docs/model.md, Simulation).

Lanes may be different tests, operating points and unit parameters; they share one turbine
characteristic and head. Lanes are independent, so each runs in the compiled core to its own
length (the same numbers as holding its last frequency until the longest ends and cutting it
back, which ``Lockstep.run`` over a padded ``(steps, n)`` trajectory does).
"""

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .. import DT
from ..kinds import build_signal, operating_point_for  # noqa: F401 (both importable here)
from ..signals.catalog import parse_test
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..topics import SIGNAL_KEYS
from ..unit_config import UnitConfig
from .lanes import BATCH_KEYS, batch_key, build_lanes  # noqa: F401 (importable here as before)
from .spec import RunRequest, cut_signal, with_settle_option  # noqa: F401 (importable)
from .stepper import Lockstep

#: Recorded signals per tick, in topic order: the ``key`` of each of
#: kaplan_fcr_ros.topics.SIGNAL_TOPICS (the one place the names are written).
SIGNALS = SIGNAL_KEYS


@dataclass
class RunResult:
    """One lane's recorded signals (arrays of one sample per tick) and metadata.

    Unpacks as ``t, f, P``: time (s), frequency (Hz), power (MW).
    """

    t: np.ndarray
    signals: dict
    metadata: dict = field(default_factory=dict)

    def __iter__(self):
        return iter((self.t, self.signals['frequency'], self.signals['power_mw']))

    def __getitem__(self, name):
        return self.signals[name]


def make_request(test, load=0.6, droop=0.04, fcr_n_droop=None, unit=None,
                 edition=DEFAULT_EDITION, endurance=False, stop_s=None, settle_s=None):
    """Build a :class:`RunRequest` from command-line style arguments (``stop_s``: cut the
    signal after that many seconds, recorded as the run option ``stop_s``; ``settle_s``: a
    settle phase of that many seconds before it, the run option ``settle_s``)."""
    test = parse_test(test) if isinstance(test, str) else test
    unit = unit or UnitConfig.load()
    load_edition(edition)
    op = operating_point_for(test, load, droop, fcr_n_droop, unit)
    signal = build_signal(test, edition, endurance, combination=op.fcr_n_droop > 0)
    options = {}
    if stop_s is not None:
        signal = cut_signal(signal, stop_s)
        options['stop_s'] = float(stop_s)
    request = RunRequest(unit, test, op, signal, str(edition), endurance, options)
    return with_settle_option(request, settle_s)


#: The unit keys every lane of one ``simulate`` batch must share: the compiled kernel holds
#: one turbine characteristic table (``unit.characteristic``, loaded at
#: ``unit.nominal_head_m``), one combination polynomial and one cam power curve for all lanes
#: of a call, both fitted at the head ratio ``unit.head_m / unit.nominal_head_m``
#: (sim/kernel.py: ``tables``, ``comb``, ``cam``). Every other unit key may differ per lane.
class _Progress:
    """A small progress bar on stderr, shown for runs longer than a few seconds on a TTY."""

    def __init__(self, total, label, enabled):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.monotonic()
        self.shown = -1

    def update(self, k):
        if not self.enabled or time.monotonic() - self.start < 2.0:
            return
        pct = int(100 * k / self.total)
        if pct != self.shown:
            self.shown = pct
            bar = '#' * (pct // 4)
            sys.stderr.write(f'\r{self.label} [{bar:<25}] {pct:3d} %')
            sys.stderr.flush()

    def close(self):
        if self.enabled and self.shown >= 0:
            sys.stderr.write('\n')


def simulate(requests, progress=True, label='simulating', record=None):
    """
    Run one or more requests as lanes of one batch; returns a list of :class:`RunResult`.

    Deterministic: the same requests give bit-identical results, and a lane's result does
    not depend on which other lanes run beside it. ``record`` (names from ``SIGNALS``) keeps
    only those signals in the results; the others are not stored at all, which saves memory
    for many long lanes (default: all). The whole run is one compiled loop per chunk of
    ticks (sim/kernel.py); each lane runs to its own length.
    """
    if not isinstance(requests, (list, tuple)):
        requests = [requests]
    keep = SIGNALS if record is None else tuple(record)
    unknown = [name for name in keep if name not in SIGNALS]
    if unknown:
        raise ValueError(f'record: unknown signal(s) {", ".join(unknown)} '
                         f'(expected some of {", ".join(SIGNALS)})')
    governor, plant, models = build_lanes(requests)
    lengths = [len(r.signal.f) for r in requests]
    steps = max(lengths)
    # ``progress`` may be a callable ``progress(done_steps, total_steps)`` (prequal's report).
    report = progress if callable(progress) else None
    bar = _Progress(steps, label, progress and report is None)

    def tick_progress(k):
        bar.update(k)
        if report is not None:
            report(k, steps)

    stored = [name for name in SIGNALS if name in keep]
    buf, slot, starts = Lockstep(governor, plant).run_signals(
        [r.signal.f for r in requests], stored, tick_progress)
    bar.close()
    if report is not None:
        report(steps, steps)
    results = []
    for i, (r, m) in enumerate(zip(requests, models)):
        length, a = lengths[i], int(starts[i])
        signals = {name: buf[slot[SIGNALS.index(name)], a:a + length] for name in keep}
        for name in ('performance_up', 'performance_down'):
            if name in signals:
                signals[name] = signals[name].astype(bool)
        results.append(RunResult(np.arange(length) * DT, signals, r.metadata(m)))
    return results


#: Lane-steps of one ``simulate`` call in :func:`simulate_batched` (with every signal
#: recorded, 72 bytes per lane-step: about 0.6 GB per call).
MAX_LANE_STEPS = 8_000_000


def batches(requests, max_lane_steps=MAX_LANE_STEPS):
    """
    The ``simulate`` calls ``requests`` need: lists of their indices, each list lanes of one
    :func:`batch_key` (a call cannot mix characteristics or heads) of at most
    ``max_lane_steps`` lane-steps together (a longer lane runs alone), in the order the
    requests come within each key, the keys in the order they first come.
    """
    if max_lane_steps < 1:
        raise ValueError(f'max_lane_steps: {max_lane_steps!r}, expected at least 1')
    by_key, keys = {}, {}
    for i, r in enumerate(requests):
        key = keys.get(id(r.unit))
        if key is None:  # (a sweep's requests share a unit per set)
            key = keys[id(r.unit)] = batch_key(r.unit)
        by_key.setdefault(key, []).append(i)
    out = []
    for members in by_key.values():
        batch, steps = [], 0
        for i in members:
            length = len(requests[i].signal.f)
            if batch and steps + length > max_lane_steps:
                out.append(batch)
                batch, steps = [], 0
            batch.append(i)
            steps += length
        out.append(batch)
    return out


def simulate_batched(requests, max_lane_steps=MAX_LANE_STEPS, progress=False,
                     label='simulating', record=None):
    """
    :func:`simulate` of any number of requests in bounded batches (:func:`batches`): yields
    ``(indices, results)`` per batch as it is done, so that a caller can score each run and
    let its signals go before the next batch runs (memory bounded by one batch). The one
    batching rule of every path that simulates many runs (programme, sweeps, fits).

    ``progress``: as :func:`simulate`'s, a callable ``progress(done, total)`` counted in the
    ticks of each batch's longest lane, summed over the batches.
    """
    requests = list(requests)
    plan = batches(requests, max_lane_steps)
    longest = [max(len(requests[i].signal.f) for i in batch) for batch in plan]
    total, done = sum(longest), 0
    for batch, steps in zip(plan, longest):
        report = (lambda k, _n, offset=done: progress(offset + k, total)) \
            if callable(progress) else progress
        results = simulate([requests[i] for i in batch], progress=report, label=label,
                           record=record)
        done += steps
        yield batch, results


def simulate_all(requests, max_lane_steps=MAX_LANE_STEPS, progress=False, label='simulating',
                 record=None):
    """The results of :func:`simulate_batched` in the order of ``requests`` (a list)."""
    requests = list(requests)
    out = [None] * len(requests)
    for batch, results in simulate_batched(requests, max_lane_steps, progress, label, record):
        for i, result in zip(batch, results):
            out[i] = result
    return out
