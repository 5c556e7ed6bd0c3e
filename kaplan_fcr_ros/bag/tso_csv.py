"""
The TSOs' logged-data exchange format (docs/requirements.md): CSV, comma-delimited, '.'
decimals, CRLF records, first field ``DateTime`` as ``YYYYMMDDThhmmss.nnn``, a header row of
column names; sine files carry the period in every header (``DateTime40``, ``InsAcPow40``).
Blank fields are non-applicable (read as NaN).

The reader (:func:`read_tso_csv`) also takes what real loggers write (BOM, ';' delimiters with
',' decimals, a units row, kW, local time with summer time, dropped records, clock drift) and
refuses the rest with an :class:`~kaplan_fcr_ros.errors.InputError` naming file, line and
column; the export side writes the plain format only.

File name: ``[Resource]_[Service]_[TestType]_[Area]_[Timezone]_[Interval]_[SamplingRate]_[Date].csv``
with ``Service`` one of ``Fcrn``, ``FcrdUp``, ``FcrdDo``.
"""

import csv
import io
import re
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..input_files import CSV_BYTES, read_bytes, shown_name

SERVICES = {'fcr-n': 'Fcrn', 'fcr-d-up': 'FcrdUp', 'fcr-d-down': 'FcrdDo'}
PRODUCTS = {v.lower(): k for k, v in SERVICES.items()}
TIME_FORMAT = '%Y%m%dT%H%M%S.%f'
#: Default start time of exported simulated runs (sim time 0).
DEFAULT_START = datetime(2026, 1, 1, tzinfo=timezone.utc)


#: Longest field accepted (characters): a TSO record holds numbers and a time stamp.
MAX_FIELD_CHARS = 256
#: Most columns accepted (a TSO log has a few dozen).
MAX_COLUMNS = 1000
#: Power columns the format gives in MW (a units row or ``power_unit`` may say kW).
POWER_COLUMNS = ('InsAcPow', 'CalcBaseline')
FREQUENCY_COLUMNS = ('ApplFreqSig', 'GridFreq')
#: Columns the scorer reads; a units row must give them a unit it understands.
KNOWN_COLUMNS = POWER_COLUMNS + FREQUENCY_COLUMNS + (
    'GuideVane', 'BladeAng', 'ContSetP', 'ContOutSig', 'PerfModeUp', 'PerfModeDown')
POWER_UNITS = {'mw': 1.0, 'kw': 1e-3}
#: No hydro unit is this large in MW: a larger median power is a file in kW (or W).
MAX_PLAUSIBLE_MW = 2000.0
#: Time-zone names a file name may carry: fixed offsets, and zones with EU summer time
#: (``CET`` is central European civil time, CET in winter and CEST in summer).
FIXED_ZONES = {'utc': 0, 'gmt': 0, 'z': 0}
DST_ZONES = {'cet': 'CET', 'cest': 'CET', 'met': 'MET', 'eet': 'EET', 'eest': 'EET',
             'wet': 'WET', 'west': 'WET'}
_TIME = re.compile(r'(\d{4})(\d{2})(\d{2})T(\d{2})(\d{2})(\d{2})(?:[.,](\d{1,6}))?', re.ASCII)
_NUMBER = re.compile(r'[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?', re.ASCII)
_OFFSET = re.compile(r'(?:utc|gmt)([+-])(\d{1,2})(?::?(\d{2}))?', re.ASCII)
_EPOCH = datetime(1970, 1, 1)


@dataclass
class TsoLog:
    """
    One TSO CSV file: time (s from the first record), columns (power in MW), and what the
    name says. ``lines`` holds each record's line number in the file; ``notes`` what the
    reader accepted beyond the plain format (BOM, time zone, units row, kW, gaps, drift).
    """

    path: Path
    t: np.ndarray
    columns: dict = field(default_factory=dict)
    start: datetime = DEFAULT_START
    period_s: float = 0.0
    service: str = ''
    test_type: str = ''
    resource: str = ''
    lines: np.ndarray = None
    units: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    timezone: str = 'UTC'
    rate_hz: float = 0.0

    @property
    def product(self):
        return PRODUCTS.get(self.service.lower(), '')

    def column(self, name):
        if name not in self.columns:
            raise InputError(f'{self.path}: no column {name!r} (has '
                             f'{", ".join(self.columns) or "none"})')
        return self.columns[name]


def parse_datetime(text):
    """A ``YYYYMMDDThhmmss.nnn`` time stamp as an aware UTC datetime."""
    naive = _naive_time(text)
    if naive is None:
        raise InputError(f'DateTime {text!r}: expected YYYYMMDDThhmmss.nnn, e.g. '
                         '20160330T093702.012')
    return naive.replace(tzinfo=timezone.utc)


def _naive_time(text, decimal_comma=False):
    match = _TIME.fullmatch(text.strip())
    if not match or (not decimal_comma and ',' in text):
        return None
    y, mo, d, h, mi, s, frac = match.groups()
    try:
        stamp = datetime(int(y), int(mo), int(d), int(h), int(mi), int(s))
    except ValueError:
        return None
    if frac:
        stamp = stamp + timedelta(microseconds=int(frac.ljust(6, '0')))
    return stamp


def parse_name(path):
    """``(resource, service, test_type, period_s)`` from a TSO file name (blank if absent)."""
    parts = Path(path).stem.split('_')
    if len(parts) < 3:
        return '', '', '', 0.0
    resource, service, test_type = parts[0], parts[1], parts[2]
    match = re.search(r'(\d+(?:\.\d+)?)$', test_type)
    period = float(match.group(1)) if match and 'sin' in test_type.lower() else 0.0
    return resource, service, test_type, period


def name_fields(path):
    """``(timezone, rate_hz)`` a TSO file name gives (``''`` / 0 when it is not a TSO name)."""
    parts = Path(path).stem.split('_')
    if len(parts) < 5 or parts[1].lower() not in PRODUCTS:
        return '', 0.0
    rate = 0.0
    if len(parts) >= 7:
        match = re.fullmatch(r'(\d+(?:\.\d+)?)hz', parts[6].lower())
        rate = float(match.group(1)) if match else 0.0
    return parts[4], rate


def resolve_zone(name, where):
    """``(kind, value)``: ``('fixed', offset_s)`` or ``('zone', ZoneInfo)`` for a zone name."""
    key = name.strip().lower()
    if key in FIXED_ZONES:
        return 'fixed', FIXED_ZONES[key]
    match = _OFFSET.fullmatch(key)
    if match:
        sign, hours, minutes = match.groups()
        offset = int(hours) * 3600 + int(minutes or 0) * 60
        if offset <= 14 * 3600:
            return 'fixed', offset if sign == '+' else -offset
    if key in DST_ZONES:
        from zoneinfo import ZoneInfo
        try:
            return 'zone', ZoneInfo(DST_ZONES[key])
        except Exception:  # no tz database on this machine
            raise InputError(f'{where}: time zone {name!r} needs the system time-zone '
                             'database (tzdata)') from None
    raise InputError(f'{where}: time zone {name!r}: expected UTC, UTC+hh:mm, CET, EET or WET '
                     '(CET/EET/WET with summer time)')


def _error(path, line, column, text):
    where = f'{path}, line {line}' + (f', column {column}' if column else '')
    return InputError(f'{where}: {text}')


def _decode(path, data):
    """Text lines of ``data`` (UTF-8, BOM accepted; cp1252 only in the two header lines)."""
    notes = []
    if data.startswith(b'\xef\xbb\xbf'):
        data = data[3:]
        notes.append('UTF-8 byte-order mark at the start of the file: ignored')
    elif data[:2] in (b'\xff\xfe', b'\xfe\xff'):
        raise _error(path, 1, None, 'UTF-16 text; expected ASCII or UTF-8 (save the log as '
                     'UTF-8 CSV)')
    sep = b'\n' if b'\n' in data else b'\r'
    raw = data.split(sep)
    if raw and raw[-1] == b'':
        raw.pop()
        complete_end = True
    else:
        complete_end = False
    try:
        text = data.decode('utf-8')
        lines = text.split(sep.decode())
        if complete_end:
            lines.pop()
        lines = [x[:-1] if x.endswith('\r') else x for x in lines]
        return lines, notes, complete_end
    except UnicodeDecodeError:
        pass
    lines = []
    for number, line in enumerate(raw, start=1):
        line = line[:-1] if line.endswith(b'\r') else line
        try:
            lines.append(line.decode('utf-8'))
        except UnicodeDecodeError as exc:
            if number <= 2:
                lines.append(line.decode('cp1252', errors='replace'))
                notes.append(f'line {number}: not UTF-8, read as Windows-1252 (cp1252) text')
                continue
            before = line[:exc.start]
            column = before.count(b',') + before.count(b';') + 1
            first = raw[0].decode('cp1252', errors='replace').strip('\ufeff\r')
            header = [h.strip() for h in first.replace(';', ',').split(',')]
            raise _error(path, number, _label(header, column),
                         f'byte 0x{line[exc.start]:02x} is not UTF-8 text; expected ASCII '
                         'numbers and time stamps') from None
    return lines, notes, complete_end


def _label(header, j):
    """Column ``j`` (1-based) by its header name, else by its number."""
    if header and j <= len(header) and header[j - 1]:
        return header[j - 1]
    return f'{j} (field {j})'


def _split(path, number, line, delimiter, header=None):
    if len(line) > MAX_FIELD_CHARS * 64:
        for j, cell in enumerate(line.split(delimiter), start=1):
            if len(cell) > MAX_FIELD_CHARS:
                raise _error(path, number, _label(header, j), f'field of {len(cell)} '
                             f'characters, expected at most {MAX_FIELD_CHARS}')
    if '"' in line:
        try:
            cells = next(csv.reader([line], delimiter=delimiter, strict=True))
        except csv.Error as exc:
            raise _error(path, number, None, f'not a CSV record ({exc})') from None
    else:
        cells = line.split(delimiter)
    for j, cell in enumerate(cells, start=1):
        if len(cell) > MAX_FIELD_CHARS:
            raise _error(path, number, _label(header, j), f'field of {len(cell)} characters, '
                         f'expected at most {MAX_FIELD_CHARS}')
    return cells


def _number(cell, decimal_comma):
    """A float, NaN for a blank (or ``NaN``) field, None when not a number."""
    if not cell:
        return np.nan
    if cell.isascii() and '_' not in cell:
        try:
            value = float(cell)
        except ValueError:
            value = None
        if value is not None and np.isfinite(value):
            return value
    if cell.lower() == 'nan':
        return np.nan
    if decimal_comma and cell.count(',') == 1 and '.' not in cell:
        cell = cell.replace(',', '.')
    if _NUMBER.fullmatch(cell):
        value = float(cell)
        return value if np.isfinite(value) else None
    return None


def _header(path, line_no, cells):
    if len(cells) > MAX_COLUMNS:
        raise _error(path, line_no, None, f'{len(cells)} columns, expected at most '
                     f'{MAX_COLUMNS}')
    header = [h.strip() for h in cells]
    match = re.fullmatch(r'DateTime(\d+(?:\.\d+)?)?', header[0])
    if not match:
        # Not quoted: a file that is no TSO log may be anyone's (a password file, a key).
        shown = shown_name(header[0])
        raise _error(path, line_no, '1', f'the first column{shown} is not DateTime; expected '
                     'a TSO log (DateTime, or DateTime<period> in a sine file)')
    period = float(match.group(1)) if match.group(1) else 0.0
    suffix = match.group(1) or ''
    names = []
    for j, name in enumerate(header[1:], start=2):
        if suffix and name.endswith(suffix):
            name = name[:-len(suffix)]
        elif period:
            base = re.sub(r'\d+(?:\.\d+)?$', '', name)
            if base in KNOWN_COLUMNS:
                raise _error(path, line_no, f'{j} ({name})', f'header period {name[len(base):]}'
                             f' differs from DateTime{suffix}: one sine period per file')
        names.append(name)
    seen = {}
    for j, name in enumerate(names, start=2):
        if name and name in seen:
            raise _error(path, line_no, None, f'column {name!r} appears twice (columns '
                         f'{seen[name]} and {j}): expected each column once')
        seen.setdefault(name, j)
    return period, names


def _units_row(path, line_no, names, cells):
    """Units per column from a units row (``MW``, ``kW``, ``Hz``, ``%``...)."""
    units = {}
    for name, cell in zip(names, cells[1:]):
        unit = cell.strip().strip('[]()').strip()
        if not unit:
            continue
        units[name] = unit
        low = unit.lower()
        if name in POWER_COLUMNS and low not in POWER_UNITS:
            raise _error(path, line_no, name, f'unit {unit!r}, expected MW or kW')
        if name in FREQUENCY_COLUMNS and low != 'hz':
            raise _error(path, line_no, name, f'unit {unit!r}, expected Hz')
    return units


def _utc_seconds(path, local, naive_at, lines, zone, zone_name):
    """Seconds since 1970 (UTC) of local wall-clock times (``local``: seconds since 1970 of
    the wall clock; ``naive_at(i)``: record ``i``'s as a datetime, for messages); DST switches
    resolved in order."""
    kind, value = zone
    if kind == 'fixed':
        return local - value
    hours = np.floor(local / 3600.0)
    offsets = np.empty((len(local), 2))
    exists = np.ones(len(local), dtype=bool)
    for hour in np.unique(hours):
        at = _EPOCH + timedelta(seconds=float(hour) * 3600 + 1800)
        pair = []
        for fold in (0, 1):
            aware = at.replace(fold=fold, tzinfo=value)
            pair.append(aware.utcoffset().total_seconds())
        back = (at.replace(tzinfo=value).astimezone(timezone.utc)
                .astimezone(value).replace(tzinfo=None))
        sel = hours == hour
        offsets[sel] = pair
        exists[sel] = back == at
    if not exists.all():
        i = int(np.argmin(exists))
        raise _error(path, int(lines[i]), 'DateTime', f'{naive_at(i):%Y%m%dT%H%M%S} does not exist '
                     f'in {zone_name} (skipped by the switch to summer time)')
    utc = local - offsets[:, 0]
    ambiguous = offsets[:, 0] != offsets[:, 1]
    if ambiguous.any():
        # Autumn: the wall clock repeats an hour. Records after the clock went back are in the
        # second pass (fold 1, the winter offset).
        back = np.flatnonzero(np.diff(local) < 0) + 1
        if len(back):
            second = np.zeros(len(local), dtype=bool)
            second[back[0]:] = True
            use = ambiguous & second
            utc[use] = local[use] - offsets[use, 1]
    return utc


def _records(path, rows, width, header, delimiter, complete_end, notes):
    """
    The records ``rows`` (``(line number, text)``) field by field, each checked: returns
    ``(local, texts, line_numbers, columns)`` (local wall-clock seconds since 1970, the time
    stamps as written, the line numbers, one list of floats per column after DateTime), or
    raises the InputError that names the first bad field's line and column.
    """
    decimal_comma = delimiter == ';'
    decimals = "',' or '.'" if decimal_comma else "'.'"
    naive, texts, line_numbers = [], [], []
    data = [[] for _ in range(width - 1)]
    for k, (number, line) in enumerate(rows):
        cells = _split(path, number, line, delimiter, header)
        if len(cells) > width:
            extra = cells[width:]
            if any(c.strip() for c in extra):
                raise _error(path, number, None, f'{len(cells)} fields, header has {width}')
            cells = cells[:width]
        if len(cells) < width:
            if k == len(rows) - 1 and not complete_end and len(rows) > 2:
                notes.append(f'line {number}: incomplete last record ({len(cells)} of {width} '
                             'fields, no line end): dropped')
                break
            cells = cells + [''] * (width - len(cells))
        stamp = _naive_time(cells[0], decimal_comma)
        if stamp is None:
            raise _error(path, number, 'DateTime', f'{cells[0].strip()[:40]!r}: expected '
                         'YYYYMMDDThhmmss.nnn, e.g. 20160330T093702.012')
        naive.append(stamp)
        texts.append(cells[0].strip())
        line_numbers.append(number)
        for j, cell in enumerate(cells[1:]):
            value = _number(cell.strip(), decimal_comma)
            if value is None:
                raise _error(path, number, _label(header, j + 2),
                             f'{cell.strip()[:40]!r} is not a finite number (expected '
                             f'{decimals} decimals, blank when not applicable)')
            data[j].append(value)
    local = np.array([(x - _EPOCH).total_seconds() for x in naive])
    return local, texts, np.array(line_numbers), data


_DIGIT_AT = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14])
_COMMA, _NEWLINE = ord(','), ord('\n')


class _StampTexts:
    """The time stamps of a file read whole, as text on demand (for messages)."""

    def __init__(self, codes):
        self._codes = codes

    def __getitem__(self, i):
        return self._codes[i].tobytes().decode('ascii')

    def __len__(self):
        return len(self._codes)


def _plain_records(rows, width):
    """
    The records of a plain file at once, or None where :func:`_records` must read them.

    Plain: ','-delimited without quotes, ASCII without '_', every record ``width`` fields,
    every time stamp ``YYYYMMDDThhmmss.nnn`` of one length (1 to 6 fraction digits) and a
    valid date, every field blank, ``NaN`` or a finite number as Python's ``float`` reads it
    (numpy's ``loadtxt`` reads them with Python's own parser). That is what loggers and
    ``export-csv`` write; for it the result equals :func:`_records`' (the same floats, the
    same seconds), four to seven times faster. Anything else, valid or not, goes the
    field-by-field way, which also words every error.
    """
    texts = [line for _number, line in rows]
    body = '\n'.join(texts)
    if '"' in body or '_' in body or not body.isascii():
        return None
    low = body.lower()
    if 'inf' in low or '-nan' in low or '+nan' in low or 'nan(' in low:
        return None  # refused field by field (not finite, or no NaN the format writes)
    if max(map(len, texts)) > MAX_FIELD_CHARS:
        return None  # a long record may hold a long field: checked field by field
    buf = np.frombuffer(body.encode('ascii'), dtype=np.uint8)
    breaks = np.flatnonzero(buf == _NEWLINE)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(buf)]])
    line_of_comma = np.searchsorted(breaks, np.flatnonzero(buf == _COMMA))
    if (np.bincount(line_of_comma, minlength=len(starts)) != width - 1).any():
        return None  # a record with more or fewer fields
    length = texts[0].find(',') if width > 1 else len(texts[0])
    if not 17 <= length <= 22 or (ends - starts < length).any():
        return None
    codes = buf[starts[:, None] + np.arange(length)]
    ended = (buf[starts + length] != _COMMA) if width > 1 else (ends - starts != length)
    if ended.any():
        return None  # time stamps of different lengths (or more after one, in a lone column)
    local = _plain_stamps(codes)
    if local is None:
        return None
    data = []
    if width > 1:
        # Blank fields as NaN: ',,' twice (a run of blanks), then a blank last field.
        filled = body.replace(',,', ',nan,').replace(',,', ',nan,').replace(',\n', ',nan\n')
        if filled.endswith(','):
            filled += 'nan'
        try:
            values = np.loadtxt(io.StringIO(filled), delimiter=',', usecols=range(1, width),
                                ndmin=2, comments=None, dtype=float)
        except ValueError:
            return None
        if np.isinf(values).any() or values.shape != (len(texts), width - 1):
            return None
        data = list(values.T.copy())
    line_numbers = np.array([number for number, _line in rows])
    return local, _StampTexts(codes), line_numbers, data


def _plain_stamps(codes):
    """Local seconds since 1970 of ``YYYYMMDDThhmmss.n...`` stamps (``codes``: their bytes,
    one row each), or None when one is not of that form or not a valid time."""
    length = codes.shape[1]
    digits = codes.astype(np.int64) - ord('0')
    fraction = digits[:, 16:]
    if (codes[:, 8] != ord('T')).any() or (codes[:, 15] != ord('.')).any() or \
            ((digits[:, _DIGIT_AT] < 0) | (digits[:, _DIGIT_AT] > 9)).any() or \
            ((fraction < 0) | (fraction > 9)).any():
        return None

    def number(first, last):
        value = np.zeros(len(codes), dtype=np.int64)
        for j in range(first, last):
            value = value * 10 + digits[:, j]
        return value
    year, month, day = number(0, 4), number(4, 6), number(6, 8)
    hour, minute, second = number(9, 11), number(11, 13), number(13, 15)
    # Years 1900-2199 only: there every microsecond count is exact as a float (below 2**53),
    # so the seconds equal the field-by-field way's to the last bit.
    if (year < 1900).any() or (year > 2199).any() or ((month < 1) | (month > 12)).any() or \
            (day < 1).any() or \
            (hour > 23).any() or (minute > 59).any() or (second > 59).any():
        return None
    months = (year - 1970) * 12 + (month - 1)
    first_day = months.astype('datetime64[M]').astype('datetime64[D]')
    days = first_day + (day - 1).astype('timedelta64[D]')
    if (days.astype('datetime64[M]') != months.astype('datetime64[M]')).any():
        return None  # e.g. 30 February
    micro = number(16, length) * 10 ** (6 - (length - 16))
    total = ((days.astype(np.int64) * 86400 + hour * 3600 + minute * 60 + second) * 10 ** 6
             + micro)
    return total / 1e6


def read_tso_csv(path, power_unit=None, tz=None):
    """
    Read a TSO CSV file; raises :class:`~kaplan_fcr_ros.errors.InputError` naming the file,
    line and column when malformed.

    Accepted beyond the plain format (each written into ``notes``): a UTF-8 byte-order mark;
    ';' as delimiter, then ',' or '.' decimals; a units row after the column names (``MW`` or
    ``kW`` for power, ``Hz`` for frequency); ``DateTime`` in the file name's time zone (UTC,
    ``UTC+hh:mm``, or CET/EET/WET with summer time: time stays monotonic across the switch);
    dropped records and a sampling interval off the name's rate (scored on the actual time
    stamps; more than 1 % off makes the test not evaluable where field logs are scored,
    evaluation/consistency.py); ``NaN`` fields as blanks; an incomplete last record (a logger cut off) dropped.

    ``power_unit``: ``'MW'`` or ``'kW'`` for files without a units row (the format's MW by
    default; a kW file is never guessed: a median power above 2000 MW is refused).
    ``tz``: the time zone of ``DateTime``, overriding the file name's (e.g. ``UTC+01:00`` for a
    logger kept on CET without summer time); default the file name's, else UTC.
    """
    path = Path(path)
    lines, notes, complete_end = _decode(path, read_bytes(path, str(path), CSV_BYTES,
                                                          'a TSO CSV log'))
    numbered = [(i, x) for i, x in enumerate(lines, start=1) if x.strip(' \t,;"')]
    if not numbered:
        raise InputError(f'{path}: empty file; expected a header and at least two records')
    head_no, head = numbered[0]
    delimiter = ';' if ';' in head and ',' not in head else ','
    decimal_comma = delimiter == ';'
    if delimiter == ';':
        notes.append("';'-delimited file: ',' or '.' accepted as decimal separator")
    period, names = _header(path, head_no, _split(path, head_no, head, delimiter))
    header = ['DateTime'] + names
    rows = numbered[1:]
    units = {}
    if rows:
        number, line = rows[0]
        cells = _split(path, number, line, delimiter, header)
        numbers = [c for c in cells[1:] if c.strip() and _number(c.strip(), decimal_comma)
                   is not None]
        if _naive_time(cells[0], decimal_comma) is None and not cells[0].strip()[:1].isdigit() \
                and not numbers:
            units = _units_row(path, number, names, cells)
            rows = rows[1:]
            notes.append(f'line {number}: units row ' + ', '.join(
                f'{k} [{v}]' for k, v in units.items()))
    if len(rows) < 2:
        raise InputError(f'{path}: {len(rows)} records, expected a header and at least two')
    width = len(names) + 1
    records = _plain_records(rows, width) if delimiter == ',' else None
    if records is None:
        records = _records(path, rows, width, header, delimiter, complete_end, notes)
    local, texts, line_numbers, data = records

    def naive_at(i):
        return _naive_time(texts[i], decimal_comma)

    # Time zone: the caller's, else the file name's, else UTC.
    name_zone, name_rate = name_fields(path)
    zone_name = tz or name_zone or 'UTC'
    zone = resolve_zone(zone_name, f'{path} (file name)' if not tz else f'{path} (option)')
    if tz and name_zone and name_zone.lower() != str(tz).lower():
        notes.append(f'DateTime read in time zone {tz} as asked; the file name says '
                     f'{name_zone}')
    if not name_zone and not tz:
        notes.append('no time zone in the file name: DateTime read as UTC')
    utc = _utc_seconds(path, local, naive_at, line_numbers, zone, zone_name)
    steps = np.diff(utc)
    if len(steps) and steps.min() <= 0:
        i = int(np.argmax(steps <= 0)) + 1
        hint = (' (a summer-time switch? the file name says UTC)'
                if zone[0] == 'fixed' and abs(steps[i - 1] + 3600) < 1 else '')
        raise _error(path, int(line_numbers[i]), 'DateTime',
                     f'{texts[i]} is not after the previous record ({texts[i - 1]}, '
                     f'line {line_numbers[i - 1]}): expected increasing time{hint}')
    if zone[0] == 'zone':
        offsets = naive_at(0) - datetime.fromtimestamp(utc[0], timezone.utc).replace(tzinfo=None)
        last = naive_at(-1) - datetime.fromtimestamp(utc[-1], timezone.utc).replace(tzinfo=None)
        if offsets != last:
            notes.append(f'DateTime crosses a summer-time switch in {zone_name}: time kept '
                         'monotonic (UTC)')
    start = datetime.fromtimestamp(float(utc[0]), timezone.utc)
    t = utc - utc[0]
    columns = {n: np.asarray(v, dtype=float) for n, v in zip(names, data) if n}
    # Power units: a units row or the caller; MW by the format; kW never guessed.
    want = str(power_unit).lower() if power_unit else None
    if want and want not in POWER_UNITS:
        raise InputError(f'power unit {power_unit!r}: expected MW or kW')
    for name in POWER_COLUMNS:
        if name not in columns:
            continue
        given = units.get(name, '').lower() or None
        if given and want and given != want:
            raise InputError(f'{path}: the units row gives {name} in {units[name]}, the '
                             f'option says {power_unit}')
        unit = given or want or 'mw'
        if unit != 'mw':
            columns[name] = columns[name] * POWER_UNITS[unit]
            notes.append(f'{name} in kW ({"units row" if given else "option"}): read as MW')
    if 'InsAcPow' in columns:
        values = columns['InsAcPow']
        if np.isfinite(values).any():
            median = float(np.nanmedian(np.abs(values)))
            if median > MAX_PLAUSIBLE_MW:
                raise InputError(f'{path}: InsAcPow median {median:.1f} MW is larger than any '
                                 'hydro unit; if the logger wrote kW, add a units row (kW) or '
                                 'give the power unit kW (--power-unit kW)')
    notes += _sampling_notes(t, name_rate)
    resource, service, test_type, name_period = parse_name(path)
    if period and name_period and abs(period - name_period) > 1e-9:
        raise InputError(f'{path}: the file name says period {name_period:g} s, the header '
                         f'DateTime{period:g}')
    return TsoLog(path, t, columns, start, period or name_period, service, test_type,
                  resource, line_numbers, units, notes, zone_name, name_rate)


def _sampling_notes(t, name_rate):
    """Notes on dropped records and on an interval off the nominal rate."""
    dt = np.diff(t)
    if not len(dt):
        return []
    median = float(np.median(dt))
    notes = []
    dropped = dt > 1.5 * median
    if dropped.any():
        missing = int(np.sum(np.rint(dt[dropped] / median) - 1))
        gaps = int(dropped.sum())
        notes.append(f'{missing} records missing in {gaps} gap{"s" if gaps > 1 else ""} '
                     f'(longest {dt.max():.3f} s): scored on the actual time stamps')
    if name_rate > 0:
        nominal = 1.0 / name_rate
        # The mean regular interval: time stamps are rounded to 1 ms, a median would hide it.
        off = float(np.mean(dt[~dropped])) / nominal - 1.0
        if abs(off) > 1e-3:
            notes.append(f'sampling interval {median:.6g} s, {off * 100:+.2f} % off the '
                         f'{name_rate:g} Hz of the file name: scored on the actual time stamps')
    return notes


def read_frequency_csv(path):
    """
    ``(t, f)`` from a CSV: TSO format (``ApplFreqSig``, else ``GridFreq``) or plain two
    columns ``time_s,frequency_hz`` with an optional header.
    """
    path = Path(path)
    raw = read_bytes(path, str(path), CSV_BYTES, 'a CSV of frequency')
    first = raw[:4096].split(b'\n', 1)[0].decode('utf-8', errors='replace').lstrip('\ufeff')
    if first.lstrip('"').startswith('DateTime'):
        log = read_tso_csv(path)
        for name in ('ApplFreqSig', 'GridFreq'):
            if name in log.columns and np.isfinite(log.columns[name]).any():
                return log.t, log.columns[name]
        raise ValueError(f'{path}: no ApplFreqSig or GridFreq column with values')
    skip = 0 if first[:1].isdigit() or first[:1] == '-' else 1
    try:
        table = np.loadtxt(io.BytesIO(raw), delimiter=',', ndmin=2, skiprows=skip)
    except ValueError as exc:
        # numpy's message quotes the cell; say only where (the file may be anyone's)
        where = re.search(r'at row (\d+), column (\d+)', str(exc))
        at = (f'line {int(where[1]) + 1 + skip}, column {where[2]} is not a number' if where
              else 'rows of equal length')
        raise ValueError(f'{path}: expected time_s,frequency_hz rows ({at})') from None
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


def _stamp_texts(start, t):
    """``start + t`` (s) as the TSO DateTime text ``YYYYMMDDTHHMMSS.mmm``, one per sample.

    As ``(start + timedelta(seconds=x)).strftime(...)`` with the milliseconds truncated, for
    all samples at once: the offsets rounded to the microsecond (as ``timedelta`` rounds them),
    the wall-clock fields of ``start`` kept as they are (its time zone is not applied)."""
    if len(t) == 0:
        return []  # (numpy's string replace fails on an empty array)
    base = np.datetime64(start.replace(tzinfo=None), 'us')
    offsets = np.round(np.asarray(t, dtype=float) * 1e6).astype(np.int64)
    stamps = (base + offsets.astype('timedelta64[us]')).astype('datetime64[ms]')  # floors
    text = np.datetime_as_string(stamps, unit='ms')  # 2026-01-01T00:00:00.010
    return np.strings.replace(np.strings.replace(text, '-', ''), ':', '').tolist()


def write_tso_csv(path, t, columns, start=DEFAULT_START, period_s=0.0, decimals=None):
    """
    Write columns (name -> array, NaN = blank) with a DateTime first column, CRLF records.

    ``decimals`` maps column names to the digits written (default 6). A row is formatted in
    one operation (a blank is what ``%f`` writes for a non-finite value, removed), which is
    several times faster than a cell at a time and writes the same bytes.
    """
    decimals = decimals or {}
    suffix = f'{period_s:g}' if period_s else ''
    names = list(columns)
    header = ','.join([f'DateTime{suffix}'] + [f'{n}{suffix}' for n in names])
    stamps = _stamp_texts(start, t)
    lines, finite = stamps, True
    if names:
        row = '%s,' + ','.join(f'%.{int(decimals.get(n, 6))}f' for n in names)
        values = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
        lines = [row % (stamp, *cells) for stamp, cells in zip(stamps, values.tolist())]
        finite = bool(np.isfinite(values).all())
    body = ''.join(line + '\r\n' for line in lines)
    if not finite:  # the stamps hold only digits, 'T' and '.': nan and inf can only be cells
        body = body.replace('-inf', '').replace('inf', '').replace('nan', '')
    Path(path).write_bytes((header + '\r\n' + body).encode('ascii'))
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
    keys = {POWER.name: 'InsAcPow', GV_POSITION.name: 'GuideVane',
            RUNNER_ANGLE.name: 'BladeAng', GV_SETPOINT.name: 'ContSetP',
            PERF_UP.name: 'PerfModeUp', PERF_DOWN.name: 'PerfModeDown'}
    if meta.get('mode') == 'realtime':
        # Stamps are arrival times, different on every topic: the samples go on the tick
        # grid as `score` pairs them (sample i of a per-tick topic is tick i), so that the
        # file scores as the bag does (before: arrival stamps in DateTime, "not after the
        # previous record", and a rate of 100.026 Hz in the name).
        t, f, raw = _real_time_columns(bag, keys)
        native = 1.0 / float(meta.get('dt_s') or 0.01)
    else:
        t, f = bag.series(FREQUENCY.name)
        native = 1.0 / float(np.median(np.diff(t)))
        t_ns = bag.topics[bag.find_topic(FREQUENCY.name)][0]
        raw = {column: _on_ticks(bag, topic, t_ns) for topic, column in keys.items()}
    step = max(1, int(round(native / rate_hz))) if rate_hz else 1
    idx = slice(None, None, step)
    scale = {'GuideVane': 100.0, 'BladeAng': 100.0, 'ContSetP': 100.0}
    columns = {
        'InsAcPow': raw['InsAcPow'][idx],
        'GridFreq': np.asarray(f)[idx],
        'ApplFreqSig': np.asarray(f)[idx],
        'CalcBaseline': np.full(len(t[idx]), meta.get('baseline_mw', np.nan) or np.nan),
        **{c: raw[c][idx] * scale[c] for c in ('GuideVane', 'BladeAng', 'ContSetP')},
        'PerfModeUp': raw['PerfModeUp'][idx],
        'PerfModeDown': raw['PerfModeDown'][idx],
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
    given, area = area, re.sub(r'[^A-Za-z0-9]', '', str(area))  # a name part, never a path
    if not area:
        raise InputError(f'--area {given!r}: expected letters and digits, e.g. SE3')
    rate = native / step
    tt = t[idx]
    name = file_name(resource, meta.get('product', 'fcr-n'), test_type, DEFAULT_START,
                     float(tt[-1] - tt[0]), round(rate, 3), area)
    # The TSO name does not carry the operating point: add it after the date, so that two
    # runs of one test at different points never share a name.
    name = name[:-len('.csv')] + operating_point_suffix(meta) + '.csv'
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / name
    i = 2
    while path.exists():  # never overwrite: a second file of the same run gets _2, _3...
        path = out_dir / f'{name[:-len(".csv")]}_{i}.csv'
        i += 1
    return write_tso_csv(path, tt - tt[0], columns, DEFAULT_START,
                         period if test_type.startswith('Sine') else 0.0, decimals)


def _on_ticks(bag, topic, t_ns):
    """A topic's values on the frequency's tick stamps; blank (NaN) where it has none."""
    out = np.full(len(t_ns), np.nan)
    try:
        stamps, values = bag.topics[bag.find_topic(topic)]
    except ValueError:
        return out  # not in the bag (an optional topic)
    values = np.asarray(values, dtype=float)
    if len(stamps) == len(t_ns) and np.array_equal(stamps, t_ns):
        out[:] = values
    elif len(stamps):  # a topic not published, or not on every tick: match stamps
        at = np.clip(np.searchsorted(t_ns, stamps), 0, len(t_ns) - 1)
        hit = t_ns[at] == stamps
        out[at[hit]] = values[hit]
    return out


def _real_time_columns(bag, keys):
    """
    A real-time bag's samples on its tick grid, ``(t, frequency, {column: values})``: the
    ticks `score` scores, paired as it pairs them (:func:`.pairing.pair_by_count`: frequency
    tick k with plant sample k after those the plant ran before the run), and the setpoint
    each plant tick ran with (``plant/timing``'s ``used``; blank without that record).
    """
    from ..topics import (FREQUENCY, GV_POSITION, GV_SETPOINT, PERF_DOWN, PERF_UP,
                          PLANT_TIMING, POWER, RUNNER_ANGLE, TICK_TIMES, real_time_ticks)
    from .pairing import pair_by_count
    meta = bag.metadata or {}

    def values(topic):
        try:
            return np.asarray(bag.topics[bag.find_topic(topic)][1])
        except ValueError:
            return np.zeros(0)
    topics = {'frequency': FREQUENCY, 'power_mw': POWER, 'gv_position': GV_POSITION,
              'runner_angle': RUNNER_ANGLE, 'performance_up': PERF_UP,
              'performance_down': PERF_DOWN}
    plant = bag._json(PLANT_TIMING.name)
    ticks_run, skip = real_time_ticks(bag._json(TICK_TIMES.name), plant)
    n, signals, _notes = pair_by_count({k: values(t.name) for k, t in topics.items()},
                                       ticks_run, skip)

    def column(key):
        got = signals.get(key)
        return np.full(n, np.nan) if got is None else np.asarray(got, dtype=float)
    setpoint = np.full(n, np.nan)
    used = plant.get('used') if isinstance(plant, dict) else None
    if isinstance(used, list) and used:
        arrivals = np.asarray(values(GV_SETPOINT.name), dtype=float)
        which = np.asarray(used[skip:skip + n], dtype=np.int64)
        ok = (which >= 0) & (which < len(arrivals))
        part = setpoint[:len(which)]
        part[ok] = arrivals[which[ok]]
    raw = {keys[topic.name]: column(key) for key, topic in topics.items()
           if topic.name in keys}
    raw[keys[GV_SETPOINT.name]] = setpoint
    t = np.arange(n) * float(meta.get('dt_s') or 0.01)
    return t, column('frequency'), raw


def operating_point_suffix(meta):
    """``_Y0.6_Ep0.04`` (and ``_EpN0.04`` for a combination test) from run metadata."""
    op = meta.get('operating_point') or {}
    parts = []
    try:
        if op.get('load_gv') is not None:
            parts.append(f'Y{float(op["load_gv"]):g}')
        product = meta.get('product', '')
        fcr_n, fcr_d = float(op.get('fcr_n_droop') or 0), float(op.get('fcr_d_droop') or 0)
        if product.startswith('fcr-d') and fcr_d:
            parts.append(f'Ep{fcr_d:g}')
            if fcr_n:
                parts.append(f'EpN{fcr_n:g}')
        elif fcr_n:
            parts.append(f'Ep{fcr_n:g}')
    except (TypeError, ValueError):
        return ''
    return ''.join('_' + re.sub(r'[^A-Za-z0-9.]', '', p) for p in parts)
