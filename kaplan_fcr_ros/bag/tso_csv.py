"""
The TSOs' logged-data exchange format (docs/requirements.md): CSV, comma-delimited, '.'
decimals, CRLF records, first field ``DateTime`` as ``YYYYMMDDThhmmss.nnn``, a header row of
column names; sine files carry the period in every header (``DateTime40``, ``InsAcPow40``).
Blank fields are non-applicable (read as NaN).

File name: ``[Resource]_[Service]_[TestType]_[Area]_[Timezone]_[Interval]_[SamplingRate]_[Date].csv``
with ``Service`` one of ``Fcrn``, ``FcrdUp``, ``FcrdDo``.
"""

import csv
import re
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

SERVICES = {'fcr-n': 'Fcrn', 'fcr-d-up': 'FcrdUp', 'fcr-d-down': 'FcrdDo'}
PRODUCTS = {v.lower(): k for k, v in SERVICES.items()}
TIME_FORMAT = '%Y%m%dT%H%M%S.%f'
#: Default start time of exported simulated runs (sim time 0).
DEFAULT_START = datetime(2026, 1, 1, tzinfo=timezone.utc)


@dataclass
class TsoLog:
    """One TSO CSV file: time (s from the first record), columns, and what the name says."""

    path: Path
    t: np.ndarray
    columns: dict = field(default_factory=dict)
    start: datetime = DEFAULT_START
    period_s: float = 0.0
    service: str = ''
    test_type: str = ''
    resource: str = ''

    @property
    def product(self):
        return PRODUCTS.get(self.service.lower(), '')

    def column(self, name):
        if name not in self.columns:
            raise ValueError(f'{self.path}: no column {name!r} (has '
                             f'{", ".join(self.columns) or "none"})')
        return self.columns[name]


def parse_datetime(text):
    try:
        return datetime.strptime(text.strip(), TIME_FORMAT).replace(tzinfo=timezone.utc)
    except ValueError:
        raise ValueError(f'DateTime {text!r}: expected YYYYMMDDThhmmss.nnn, e.g. '
                         '20160330T093702.012') from None


def parse_name(path):
    """``(resource, service, test_type, period_s)`` from a TSO file name (blank if absent)."""
    parts = Path(path).stem.split('_')
    if len(parts) < 3:
        return '', '', '', 0.0
    resource, service, test_type = parts[0], parts[1], parts[2]
    match = re.search(r'(\d+(?:\.\d+)?)$', test_type)
    period = float(match.group(1)) if match and 'sin' in test_type.lower() else 0.0
    return resource, service, test_type, period


def read_tso_csv(path):
    """Read a TSO CSV file; raises ValueError naming the file, line and field when malformed."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'{path}: no such file')
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if r and any(cell.strip() for cell in r)]
    if len(rows) < 3:
        raise ValueError(f'{path}: expected a header and at least two records')
    header = [h.strip() for h in rows[0]]
    match = re.fullmatch(r'DateTime(\d*(?:\.\d+)?)', header[0])
    if not match:
        raise ValueError(f'{path}: first column is {header[0]!r}, expected DateTime')
    period = float(match.group(1)) if match.group(1) else 0.0
    names = [re.sub(r'\d+(?:\.\d+)?$', '', h) if period else h for h in header]
    times, data = [], [[] for _ in names[1:]]
    for line, row in enumerate(rows[1:], start=2):
        if len(row) > len(names):
            raise ValueError(f'{path}, line {line}: {len(row)} fields, header has {len(names)}')
        row = row + [''] * (len(names) - len(row))
        times.append(parse_datetime(row[0]))
        for j, cell in enumerate(row[1:]):
            cell = cell.strip()
            try:
                data[j].append(float(cell) if cell else np.nan)
            except ValueError:
                raise ValueError(f'{path}, line {line}, column {names[j + 1]}: {cell!r} is not '
                                 "a number (expected '.' decimals)") from None
    start = times[0]
    t = np.array([(x - start).total_seconds() for x in times])
    resource, service, test_type, name_period = parse_name(path)
    return TsoLog(path, t, {n: np.array(v) for n, v in zip(names[1:], data)}, start,
                  period or name_period, service, test_type, resource)


def read_frequency_csv(path):
    """
    ``(t, f)`` from a CSV: TSO format (``ApplFreqSig``, else ``GridFreq``) or plain two
    columns ``time_s,frequency_hz`` with an optional header.
    """
    path = Path(path)
    with open(path) as fh:
        first = fh.readline()
    if first.startswith('DateTime'):
        log = read_tso_csv(path)
        for name in ('ApplFreqSig', 'GridFreq'):
            if name in log.columns and np.isfinite(log.columns[name]).any():
                return log.t, log.columns[name]
        raise ValueError(f'{path}: no ApplFreqSig or GridFreq column with values')
    try:
        table = np.loadtxt(path, delimiter=',', ndmin=2,
                           skiprows=0 if first[:1].isdigit() or first[:1] == '-' else 1)
    except ValueError as exc:
        raise ValueError(f'{path}: expected time_s,frequency_hz rows ({exc})') from None
    if table.shape[1] < 2:
        raise ValueError(f'{path}: expected two columns time_s,frequency_hz')
    return table[:, 0], table[:, 1]


def file_name(resource, product, test_type, start, duration_s, rate_hz, area='SE3',
              tz='UTC'):
    """The TSO file name for a test (``Interval`` as start-end times of day)."""
    end = start + timedelta(seconds=duration_s)
    interval = f'{start:%H%M%S}-{end:%H%M%S}'
    service = SERVICES.get(product, 'Fcrn')
    return f'{resource}_{service}_{test_type}_{area}_{tz}_{interval}_{rate_hz:g}Hz_{start:%Y%m%d}.csv'


def write_tso_csv(path, t, columns, start=DEFAULT_START, period_s=0.0, decimals=None):
    """
    Write columns (name -> array, NaN = blank) with a DateTime first column, CRLF records.

    ``decimals`` maps column names to the digits written (default 6).
    """
    decimals = decimals or {}
    suffix = f'{period_s:g}' if period_s else ''
    names = list(columns)
    lines = [','.join([f'DateTime{suffix}'] + [f'{n}{suffix}' for n in names])]
    stamps = [start + timedelta(seconds=float(x)) for x in t]
    formatted = []
    for n in names:
        digits = decimals.get(n, 6)
        formatted.append(['' if not np.isfinite(v) else f'{v:.{digits}f}' for v in columns[n]])
    for i, stamp in enumerate(stamps):
        text = stamp.strftime('%Y%m%dT%H%M%S.') + f'{stamp.microsecond // 1000:03d}'
        lines.append(','.join([text] + [col[i] for col in formatted]))
    Path(path).write_bytes(('\r\n'.join(lines) + '\r\n').encode('ascii'))
    return Path(path)


def export_bag(bag_path, out_dir, rate_hz=None, area='SE3'):
    """
    Write a run's bag as a TSO CSV file in ``out_dir`` with the TSO file name; returns its path.

    Columns: ``InsAcPow`` (MW, 0.01), ``GridFreq`` and ``ApplFreqSig`` (Hz, 0.001),
    ``CalcBaseline`` (MW), ``GuideVane``, ``BladeAng`` and ``ContSetP`` (%), ``PerfModeUp`` and
    ``PerfModeDown`` (0/1). ``rate_hz`` downsamples (by whole samples); default: every sample.
    """
    from ..topics import (FREQUENCY, GV_POSITION, GV_SETPOINT, PERF_DOWN, PERF_UP, POWER,
                          RUNNER_ANGLE)
    from .reader import read_bag
    bag = read_bag(bag_path)
    meta = bag.metadata or {}
    t, f = bag.series(FREQUENCY.name)
    native = 1.0 / float(np.median(np.diff(t)))
    step = max(1, int(round(native / rate_hz))) if rate_hz else 1
    idx = slice(None, None, step)

    t_ns = bag.topics[bag.find_topic(FREQUENCY.name)][0]

    def column(topic, scale=1.0):
        """A topic's values on the frequency's ticks; blank (NaN) where it has none."""
        out = np.full(len(t), np.nan)
        try:
            stamps, values = bag.topics[bag.find_topic(topic)]
        except ValueError:
            return out[idx]  # not in the bag (an optional topic)
        values = np.asarray(values, dtype=float)
        if len(stamps) == len(t_ns) and np.array_equal(stamps, t_ns):
            out[:] = values
        elif len(stamps):  # a topic not published, or not on every tick: match stamps
            at = np.clip(np.searchsorted(t_ns, stamps), 0, len(t_ns) - 1)
            hit = t_ns[at] == stamps
            out[at[hit]] = values[hit]
        return out[idx] * scale

    columns = {
        'InsAcPow': column(POWER.name),
        'GridFreq': np.asarray(f)[idx],
        'ApplFreqSig': np.asarray(f)[idx],
        'CalcBaseline': np.full(len(t[idx]), meta.get('baseline_mw', np.nan) or np.nan),
        'GuideVane': column(GV_POSITION.name, 100.0),
        'BladeAng': column(RUNNER_ANGLE.name, 100.0),
        'ContSetP': column(GV_SETPOINT.name, 100.0),
        'PerfModeUp': column(PERF_UP.name),
        'PerfModeDown': column(PERF_DOWN.name),
    }
    decimals = {'InsAcPow': 2, 'GridFreq': 3, 'ApplFreqSig': 3, 'CalcBaseline': 2,
                'GuideVane': 3, 'BladeAng': 3, 'ContSetP': 3, 'PerfModeUp': 0,
                'PerfModeDown': 0}
    kind = meta.get('kind', 'replay')
    period = meta.get('period_s') or 0.0
    test_type = {'step': 'Step', 'ramp': 'Ramp', 'replay': 'Normal'}.get(
        kind, f'Sine{period:g}')
    resource = str((meta.get('unit') or {}).get('unit', {}).get('name', 'unit'))
    resource = re.sub(r'[^A-Za-z0-9]', '', resource) or 'unit'
    rate = native / step
    tt = t[idx]
    name = file_name(resource, meta.get('product', 'fcr-n'), test_type, DEFAULT_START,
                     float(tt[-1] - tt[0]), round(rate, 3), area)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_tso_csv(out_dir / name, tt - tt[0], columns, DEFAULT_START,
                         period if kind == 'sine' else 0.0, decimals)
