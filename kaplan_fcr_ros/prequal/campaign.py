"""
Score a field campaign: many recorded tests (TSO CSV files or bags) into one results document
of the same shape as ``prequal``'s (tests, sine groups, summary per product, diagnosis) and
the same HTML report.

Where each test's ``dP_theo`` comes from, in order of precedence:

1. the manifest's ``capacity`` for that file;
2. ``--capacity`` (one value for every CSV);
3. a bag's own ``run/metadata``;
4. computed from a unit file (``--unit``) at the test's operating point: the initial guide-vane
   opening ``Y0`` from the manifest (``initial_gv``) or read from the log itself (the mean of
   ``GuideVane``, else ``ContSetP``, over the pre-test steady state: the samples before the
   test frequency first leaves its starting value by more than 5 mHz, at most the last 30 s of
   them; for a sine test, which starts without one, over its last whole periods), the droop
   from the manifest or ``--droop``; then ``UnitModel.capacity_mw`` (the unit's steady-state
   power along its cam, the TSOs' formula), the same function ``run`` and ``prequal`` use.

Every test records how its capacity was found (``capacity_source``).

A manifest is YAML (a list of entries, or a mapping with ``name`` and ``tests``) or CSV (a
header row of keys, one entry per line, ``#`` comment lines, blank fields not given). Keys:
``file`` (required; relative paths resolve against the manifest's folder), ``id``, ``test``,
``initial_gv`` (or ``load``), ``droop``, ``fcr_n_droop``, ``capacity`` (MW),
``fcr_n_capacity`` (MW), ``period`` (s) and ``note``.
"""

import csv
import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..bag.tso_csv import read_tso_csv
from ..core.document import (build_document, check_one_device, governor_entry,
                             score_recordings)
from ..core.recording import Recording
from .. import safe_yaml
from ..errors import InputError
from ..input_files import CONFIG_BYTES, read_text, shown_name
from ..evaluation.plausibility import apply_plausibility
from ..evaluation.recordings import (csv_metadata, csv_signals, field_log_consistency, is_bag,
                                     load_bag)
from ..evaluation.series import NotEvaluable
from ..evaluation.settings import EvaluationSettings
from ..kinds import droops_of, kind_of, names_a_set
from ..provenance import origin_of, origins_text, provenance
from ..signals.catalog import parse_test
from ..signals.editions import DEFAULT_EDITION
from ..sim.spec import product_droop

KEYS = ('file', 'id', 'test', 'initial_gv', 'droop', 'fcr_n_droop', 'capacity',
        'fcr_n_capacity', 'period', 'note')
ALIASES = {'load': 'initial_gv', 'capacity_mw': 'capacity', 'fcr_n_capacity_mw':
           'fcr_n_capacity', 'period_s': 'period', 'path': 'file'}
NUMBERS = {'initial_gv': (0.0, 1.0), 'droop': (0.0, 1.0), 'fcr_n_droop': (0.0, 1.0),
           'capacity': (0.0, None), 'fcr_n_capacity': (0.0, None), 'period': (0.0, None)}
#: Pre-test steady state: samples before the frequency leaves its first value by this much.
PRE_TEST_DEVIATION_HZ = 0.005
PRE_TEST_MAX_S = 30.0
PRE_TEST_MIN_S = 2.0


@dataclass
class Entry:
    """One manifest line (or one file named on the command line)."""

    file: Path
    where: str  # 'manifest M, line N' or the file itself
    id: str = ''
    test: str = None
    initial_gv: float = None
    droop: float = None
    fcr_n_droop: float = None
    capacity: float = None
    fcr_n_capacity: float = None
    period: float = None
    note: str = ''
    extra: dict = field(default_factory=dict)


def _number(value, key, where):
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f'{where}, key {key}: {value!r} is not a number') from None
    low, high = NUMBERS[key]
    if not np.isfinite(x) or x <= low or (high is not None and x >= high):
        bound = f'between {low:g} and {high:g}' if high is not None else f'> {low:g}'
        raise InputError(f'{where}, key {key}: {value!r}, expected a number {bound}')
    return x


def _entry(raw, where, folder):
    if not isinstance(raw, dict):
        raise InputError(f'{where}: expected a mapping of keys ({", ".join(KEYS)}), '
                         f'found {raw!r}')
    data = {}
    for key, value in raw.items():
        name = ALIASES.get(str(key).strip(), str(key).strip())
        if name not in KEYS:
            raise InputError(f'{where}: unknown key {key!r} (expected {", ".join(KEYS)})')
        if name in data:
            raise InputError(f'{where}: key {name} given twice')
        data[name] = value
    if not data.get('file') or not str(data['file']).strip():
        raise InputError(f'{where}: missing key file (the CSV file or bag, relative to the '
                         'manifest\'s folder)')
    path = Path(str(data['file']).strip())
    if not path.is_absolute():
        path = Path(os.path.normpath(folder / path))
    if not path.exists():
        raise InputError(f'{where}, key file: {data["file"]!r}: no such file or bag '
                         f'(looked for {path})')
    entry = Entry(path, where)
    for key in NUMBERS:
        setattr(entry, key, _number(data.get(key), key, where))
    test = data.get('test')
    if test is not None and str(test).strip():
        test = str(test).strip()
        try:
            parse_test(f'{test}:{entry.period or 40:g}' if names_a_set(test) else test)
        except ValueError as exc:
            raise InputError(f'{where}, key test: {exc}') from None
        entry.test = test
    entry.id = str(data.get('id') or '').strip()
    entry.note = str(data.get('note') or '').strip()
    return entry


def load_manifest(path):
    """``(name, [Entry])`` of a YAML or CSV manifest; errors name the manifest line and key."""
    path = Path(path)
    text = read_text(path, f'manifest {path}', CONFIG_BYTES, 'a YAML or CSV manifest')
    folder = path.resolve().parent
    name = path.stem
    entries = []
    if path.suffix.lower() == '.csv':
        lines = [(i, line) for i, line in enumerate(text.splitlines(), start=1)
                 if line.strip() and not line.lstrip().startswith('#')]
        if len(lines) < 2:
            raise InputError(f'manifest {path}: expected a header row of keys and at least '
                             'one entry')
        delimiter = ';' if lines[0][1].count(';') > lines[0][1].count(',') else ','
        header_line, header = lines[0]
        keys = [k.strip() for k in next(csv.reader([header], delimiter=delimiter))]
        for k in keys:
            if ALIASES.get(k, k) not in KEYS:
                raise InputError(f'manifest {path}, line {header_line}: unknown column'
                                 f'{shown_name(k)} (expected {", ".join(KEYS)})')
        for number, line in lines[1:]:
            cells = next(csv.reader(io.StringIO(line), delimiter=delimiter))
            where = f'manifest {path}, line {number}'
            if len(cells) > len(keys):
                raise InputError(f'{where}: {len(cells)} fields, the header has {len(keys)}')
            raw = {k: c.strip() for k, c in zip(keys, cells) if c.strip()}
            entries.append(_entry(raw, where, folder))
    else:
        try:
            loader = safe_yaml.LimitedSafeLoader(text, f'manifest {path}')  # alias limits
            try:
                data = loader.get_single_node()
            finally:
                loader.dispose()
        except yaml.YAMLError as exc:  # PyYAML's message quotes the line: say where only
            raise safe_yaml.yaml_error(exc, f'manifest {path}') from None
        node = data
        if isinstance(data, yaml.MappingNode):
            found = {k.value: v for k, v in data.value}
            unknown = set(found) - {'name', 'tests', 'description'}
            if unknown:
                raise InputError(f'manifest {path}, line {data.start_mark.line + 1}: unknown '
                                 f'key(s) {", ".join(sorted(unknown))} (expected name, '
                                 'description, tests)')
            if 'name' in found:
                name = str(found['name'].value)
            node = found.get('tests')
        if not isinstance(node, yaml.SequenceNode) or not node.value:
            raise InputError(f'manifest {path}: expected a list of tests (each with file, '
                             'test, initial_gv, droop, capacity...)')
        for item in node.value:
            where = f'manifest {path}, line {item.start_mark.line + 1}'
            raw = safe_yaml.loads(yaml.serialize(item), where)
            entries.append(_entry(raw, where, folder))
    for i, entry in enumerate(entries):
        entry.id = entry.id or str(i + 1)
    ids = [e.id for e in entries]
    for e in entries:
        if ids.count(e.id) > 1:
            raise InputError(f'{e.where}, key id: {e.id!r} is used by more than one entry')
    seen = {}
    for e in entries:  # one log listed twice would be scored, and counted, twice
        key = (_same_file(e.file), e.test, e.period)
        if key in seen:
            raise InputError(f'{e.where}, key file: {e.file} is already listed '
                             f'({seen[key].where.removeprefix(f"manifest {path}, ")}) for the '
                             'same test; list each log once')
        seen[key] = e
    return name, entries


def _same_file(path):
    """A key that is equal for two names of one file (links, ``..``, another spelling)."""
    try:
        st = os.stat(path)
        return (st.st_dev, st.st_ino)
    except OSError:
        return str(Path(path).resolve())


def pre_test_state(t, f, column, name, path):
    """
    Mean of ``column`` over the pre-test steady state and the window used.

    The window: the samples before the frequency first leaves its starting value by more than
    ``PRE_TEST_DEVIATION_HZ``, at most the last ``PRE_TEST_MAX_S`` of them.
    """
    f0 = float(np.median(f[t <= t[0] + 1.0]))
    away = np.flatnonzero(np.abs(f - f0) > PRE_TEST_DEVIATION_HZ)
    end = float(t[away[0]]) if len(away) else float(t[-1])
    start = max(float(t[0]), end - PRE_TEST_MAX_S)
    if end - start < PRE_TEST_MIN_S:
        raise InputError(f'{path}: the frequency moves {end - t[0]:.1f} s after the first '
                         f'record; {name} needs at least {PRE_TEST_MIN_S:g} s of pre-test '
                         'steady state to read the operating point (give initial_gv in the '
                         'manifest)')
    mask = (t >= start) & (t < end)
    values = column[mask]
    if not np.isfinite(values).all():
        raise InputError(f'{path}, column {name}: blank or NaN in the pre-test steady state '
                         f'{start:.1f}-{end:.1f} s (give initial_gv in the manifest)')
    return float(values.mean()), (start, end)


def whole_periods_mean(t, column, period_s, name, path):
    """Mean of ``column`` over the last whole sine periods of a record (a sine test starts
    without a pre-test steady state; its centre is the operating point)."""
    dt = float(np.median(np.diff(t)))
    n = int((t[-1] - t[0] + dt) // period_s)
    if n < 1:
        raise InputError(f'{path}: shorter than one {period_s:g} s period; cannot read the '
                         f'operating point from {name} (give initial_gv in the manifest)')
    start = t[-1] + dt - n * period_s
    mask = t >= start - 1e-9
    values = column[mask]
    if not np.isfinite(values).all():
        raise InputError(f'{path}, column {name}: blank or NaN in {start:.1f}-{t[-1]:.1f} s '
                         '(give initial_gv in the manifest)')
    return float(values.mean()), (float(start), float(t[-1] + dt))


def operating_point(entry, log, spec, droop, fcr_n_droop):
    """The operating point dict of a CSV test and where its ``Y0`` came from."""
    droop = entry.droop if entry.droop is not None else droop
    fcr_n_droop = entry.fcr_n_droop if entry.fcr_n_droop is not None else fcr_n_droop
    if entry.initial_gv is not None:
        y0, how = entry.initial_gv, f'initial_gv {entry.initial_gv:g} ({entry.where})'
    else:
        for name in ('GuideVane', 'ContSetP'):
            column = log.columns.get(name)
            if column is not None and np.isfinite(column).any():
                if kind_of(spec).periodic:  # a sine starts without a pre-test state
                    value, (a, b) = whole_periods_mean(log.t, column, spec.period_s, name,
                                                       log.path)
                    what = 'whole sine periods'
                else:
                    f = csv_signals(log)['frequency']
                    value, (a, b) = pre_test_state(log.t, f, column, name, log.path)
                    what = 'pre-test steady state'
                y0 = value / 100.0
                how = f'Y0 = {y0:.4f} from the mean {name} over {a:.1f}-{b:.1f} s ({what})'
                break
        else:
            y0, how = None, None
    return dict({'load_gv': y0}, **droops_of(spec, droop, fcr_n_droop)), how


def _droop_text(entry, key, value):
    if getattr(entry, key) is not None:
        return f'{key.replace("_", " ")} {value:g} (manifest)'
    return f'{key.replace("_", " ")} {value:g} (--{key.replace("_", "-")})'


def resolve_capacity(entry, log, spec, unit=None, capacity=None, droop=None,
                     fcr_n_droop=None, fcr_n_capacity=None):
    """
    ``(capacity_mw, fcr_n_capacity_mw, operating_point, source)`` of a CSV test.

    ``source``: ``{'kind': manifest | option | unit, 'text': ...}``.
    """
    op, how = operating_point(entry, log, spec, droop, fcr_n_droop)
    tested_droop = product_droop(spec.product, op)
    if entry.capacity is not None:
        cap, source = entry.capacity, {'kind': 'manifest',
                                       'text': f'manifest value ({entry.where})'}
    elif capacity is not None:
        cap, source = float(capacity), {'kind': 'option', 'text': '--capacity'}
    elif unit is not None:
        if op['load_gv'] is None:
            raise InputError(f'{entry.where}: cannot read the operating point: no initial_gv '
                             'and the log has no GuideVane or ContSetP column')
        if not tested_droop:
            raise InputError(f'{entry.where}: no droop for {spec.name}; give droop in the '
                             'manifest or --droop')
        from ..model.unit import UnitModel
        model = UnitModel(unit)
        try:
            cap = model.capacity_mw(spec.product, op['load_gv'], tested_droop,
                                    op.get('fcr_n_droop') or 0.0
                                    if spec.product != 'fcr-n' else 0.0)
        except ValueError as exc:
            raise InputError(f'{entry.where}: {exc}') from None
        parts = [how, _droop_text(entry, 'droop', tested_droop)]
        if spec.product != 'fcr-n' and op.get('fcr_n_droop'):
            parts.append(_droop_text(entry, 'fcr_n_droop', op['fcr_n_droop']))
        source = {'kind': 'unit', 'unit_file': str(unit.source),
                  'text': f'computed from unit file {unit.source} at ' + ', '.join(parts)}
    else:
        raise InputError(f'{entry.where}: no capacity for {entry.file.name}: give capacity in '
                         'the manifest, --capacity, or --unit (with the droop) to compute it')
    if not cap > 0:
        raise InputError(f'{entry.where}: capacity {cap!r} MW, expected dP_theo > 0')
    n_cap = entry.fcr_n_capacity if entry.fcr_n_capacity is not None else fcr_n_capacity
    if n_cap is None and kind_of(spec).combination and op.get('fcr_n_droop') \
            and unit is not None and op['load_gv'] is not None:
        from ..model.unit import UnitModel
        n_cap = UnitModel(unit).capacity_mw('fcr-n', op['load_gv'], op['fcr_n_droop'])
        source['fcr_n_text'] = (f'FCR-N part computed from unit file {unit.source} at '
                                f'Y0 = {op["load_gv"]:.4f}, fcr_n_droop {op["fcr_n_droop"]:g}')
    elif n_cap is not None:
        source['fcr_n_text'] = ('FCR-N part: manifest value' if entry.fcr_n_capacity
                                is not None else 'FCR-N part: --fcr-n-capacity')
    if how and source['kind'] != 'unit':
        source['operating_point'] = how
    return float(cap), n_cap, op, source


def _load_entry(entry, edition, unit, options):
    """``(t, signals, meta, notes, source)`` of one entry."""
    if is_bag(entry.file):
        t, signals, meta, notes = load_bag(entry.file, plausibility=options.get('plausibility'))
        source = {'kind': 'bag', 'text': f'run/metadata of bag {entry.file.name}'}
        if entry.capacity is not None or options.get('capacity') is not None:
            cap = entry.capacity if entry.capacity is not None else options['capacity']
            kind = 'manifest' if entry.capacity is not None else 'option'
            meta = dict(meta, capacity_mw=float(cap))
            source = {'kind': kind, 'text': f'manifest value ({entry.where})' if kind ==
                      'manifest' else '--capacity'}
        return t, signals, meta, notes, source
    if entry.file.suffix.lower() != '.csv':
        raise InputError(f'{entry.where}: {entry.file}: expected a TSO .csv file or a bag')
    log = read_tso_csv(entry.file, power_unit=options.get('power_unit'),
                       tz=options.get('timezone'))
    signals = csv_signals(log)
    test = entry.test or options.get('test')
    period = entry.period or options.get('period')
    # The test and its events first (capacity filled in below).
    try:
        probe = csv_metadata(log, log.t, signals, test, 1.0, period, None, edition)
    except NotEvaluable as exc:
        # The sequence cannot be found in the data: the test is recorded as not evaluable,
        # the rest of the campaign is still scored.
        from ..evaluation.recordings import _test_from_name
        name = test or _test_from_name(log)
        if period and name and names_a_set(name):
            name = f'{name}:{period:g}'
        spec = parse_test(name)
        probe = {'test': spec.name, 'kind': spec.kind, 'product': spec.product,
                 'direction': spec.direction, 'period_s': spec.period_s or None,
                 'edition': edition, 'events': {}, 'source': str(log.path),
                 'mode': 'field data', 'not_evaluable': f'{log.path}: {exc}'}
    spec = parse_test(probe['test'])
    cap, n_cap, op, source = resolve_capacity(
        entry, log, spec, unit, options.get('capacity'), options.get('droop'),
        options.get('fcr_n_droop'), options.get('fcr_n_capacity'))
    meta = dict(probe, capacity_mw=cap, fcr_n_capacity_mw=n_cap,
                operating_point={k: v for k, v in op.items() if v is not None})
    # The same plausibility checks as `score` of a single file (evaluation/plausibility.py):
    # they need the capacity, so they come after it.
    t, clean, _lines, notes, report = apply_plausibility(
        log.t, signals, meta, options.get('plausibility'), log.lines, field_data=True)
    meta['plausibility'] = report
    if not meta.get('not_evaluable'):  # its events were found: check the log's consistency
        notes = notes + field_log_consistency(log, signals, meta)['notes']
    return t, clean, meta, log.notes + notes, source


def entries_from_paths(paths):
    """One entry per bag or CSV named (folders expanded), as if from a manifest."""
    from ..evaluation.recordings import expand
    return [Entry(Path(p), str(p), id=str(i + 1)) for i, p in enumerate(expand(paths))]


def recorded_unit(recordings):
    """The unit the recordings say they are of (its file's ``unit`` section: name, rated
    power, head...), when they all name the same one; None for field logs (they carry no
    unit file) or recordings of several (``check_one_device`` refuses those)."""
    units = {json.dumps((r.metadata.get('unit') or {}).get('unit'), sort_keys=True)
             for r in recordings}
    if len(units) != 1:
        return None
    return json.loads(units.pop())


def score_campaign(entries, name='campaign', unit=None, edition=None, settings=None,
                   manifest=None, **options):
    """
    Score entries into one results document.

    Returns ``(document, runs, sine_groups)``: ``runs`` are ``(Recording, TestResult)`` pairs
    of the tests scored one by one, for the report's time-series figures.
    ``options``: ``test``, ``period``, ``capacity``, ``fcr_n_capacity``, ``droop``,
    ``fcr_n_droop`` (the command-line defaults for every CSV), and the reading options of
    ``score``: ``power_unit``, ``timezone``, ``plausibility`` (a PlausibilitySettings).
    """
    started = time.monotonic()
    settings = settings or EvaluationSettings()
    edition = str(edition or DEFAULT_EDITION)
    recordings = []
    for entry in entries:
        try:
            t, signals, meta, notes, source = _load_entry(entry, edition, unit, options)
        except NotEvaluable as exc:
            raise InputError(f'{entry.where}: {exc}') from None
        except InputError:
            raise
        except ValueError as exc:
            text = str(exc)
            raise InputError(text if str(entry.file) in text or entry.where in text
                             else f'{entry.where}: {text}') from None
        extra = {'file': str(entry.file), 'capacity_source': source,
                 'origin': origin_of(meta)}
        if entry.note:
            extra['note'] = entry.note
        rec = Recording(t, signals, meta, list(notes), id=entry.id, path=str(entry.file),
                        extra=extra)
        extra.update(governor_entry([rec]))
        recordings.append(rec)
    check_one_device(recordings, f'campaign {name}')
    singles, groups, members = score_recordings(recordings, settings, edition, unit=unit)
    figures, series = [], {}
    for result, (rec,) in zip(singles, members):
        figures.append((rec, result))
        series[rec.id] = {'t': rec.t, 'gv': rec.signals.get('gv_position'), 'info': result.info}
    for group, recs in zip(groups, members[len(singles):]):
        sources = [dict(r.extra['capacity_source'], period_s=r.metadata.get('period_s'),
                        file=str(r.path)) for r in recs]
        kinds = {src['kind'] for src in sources}
        texts = sorted({src['text'] for src in sources})
        group.extra = {'files': [str(r.path) for r in recs],
                       'capacity_source': {'kind': kinds.pop() if len(kinds) == 1 else 'mixed',
                                           'text': '; '.join(texts), 'periods': sources},
                       'origin': origins_text(origin_of(r.metadata) for r in recs),
                       **governor_entry(recs)}
    head = {'programme': name, 'kind': 'campaign', 'edition': edition,
            'manifest': str(manifest) if manifest else None,
            'unit': unit.to_dict() if unit is not None else None,
            'unit_source': str(unit.source) if unit is not None else None,
            'recorded_unit': recorded_unit(recordings),
            'field_data': any(r.metadata.get('mode') == 'field data' for r in recordings)}
    document = build_document(singles, groups, edition, settings, unit=unit, head=head,
                              series=series,
                              provenance=provenance('campaign', unit=unit, edition=edition,
                                                    settings=settings, manifest=manifest,
                                                    inputs=[e.file for e in entries]),
                              tail={'timing_s': {'simulation': 0.0,
                                                 'total': round(time.monotonic() - started,
                                                                1)}})
    return document, figures, groups
