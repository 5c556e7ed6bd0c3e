"""
Reading real TSO CSV logs (issue 7 item 7, issue 8 item 2): hostile bytes end in one short
InputError naming file, line and column; the variants real loggers write (BOM, ';' and ','
decimals, units row, kW, time zones across a summer-time switch, dropped samples, clock
drift, no CalcBaseline) score as the plain file does.

Reference values: an FCR-N step log built here from the 2025 sequence with an ideal
proportional response of gain 0.94 up / 1.0 down on dP_theo = 3 MW around P0 = 30 MW (a 48 MW
unit), 10 mW noise, power written to 0.01 MW as the TSOs' resolution. Requirement 1
(docs/requirements.md): dP_ss_up = 0.94 * 3 = 2.82 MW, below the 0.95 * 3 = 2.85 MW limit,
so the up direction FAILs; dP_ss_down = -3.00 MW passes.
"""

from datetime import datetime, timedelta, timezone
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from kaplan_fcr_ros.bag.tso_csv import DEFAULT_START, read_tso_csv, write_tso_csv
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.recordings import load_csv
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.signals.sequences import fcr_n_step

D, P0, RATE = 3.0, 30.0, 25.0
START = datetime(2026, 4, 1, 8, 0, tzinfo=timezone.utc)


def step_log(rate=RATE, gain_up=0.94, gain_down=1.0, noise=0.01, seed=1):
    """``(t, columns)`` of an FCR-N step test sampled at ``rate`` (Hz), power in MW."""
    sig = fcr_n_step()
    step = int(round(100 / rate))
    t, f = sig.t[::step], sig.f[::step]
    d = np.clip((50.0 - f) / 0.1, -1.0, 1.0)
    rng = np.random.default_rng(seed)
    p = P0 + D * np.where(d > 0, gain_up * d, gain_down * d) + rng.normal(0, noise, len(t))
    columns = {'InsAcPow': np.round(p, 2), 'GridFreq': f, 'ApplFreqSig': f,
               'CalcBaseline': np.full(len(t), P0)}
    return t, columns


def stamp(moment, zone=None, decimal='.'):
    if zone is not None:
        moment = moment.astimezone(zone)
    return moment.strftime('%Y%m%dT%H%M%S') + decimal + f'{moment.microsecond // 1000:03d}'


def csv_bytes(t, columns, start=START, zone=None, delimiter=',', decimal='.', units=None,
              scale=None, digits=None, bom=False, newline='\r\n'):
    """The TSO CSV text of ``columns``; ``zone`` writes DateTime as that zone's wall clock."""
    scale = scale or {}
    digits = digits or {'InsAcPow': 2, 'CalcBaseline': 2, 'GridFreq': 3, 'ApplFreqSig': 3}
    names = list(columns)
    lines = [delimiter.join(['DateTime'] + names)]
    if units is not None:
        lines.append(delimiter.join([''] + [units.get(n, '') for n in names]))
    cols = []
    for n in names:
        values = np.asarray(columns[n], dtype=float) * scale.get(n, 1.0)
        fmt = f'{{:.{digits.get(n, 3)}f}}'
        cols.append(['' if not np.isfinite(v) else fmt.format(v).replace('.', decimal)
                     for v in values])
    for i, x in enumerate(t):
        moment = start + timedelta(milliseconds=round(float(x) * 1000))
        lines.append(delimiter.join([stamp(moment, zone, decimal)] + [c[i] for c in cols]))
    text = newline.join(lines) + newline
    return (b'\xef\xbb\xbf' if bom else b'') + text.encode('utf-8')


def name(tz='UTC', rate=RATE, test='Step', service='Fcrn', resource='G1'):
    return f'{resource}_{service}_{test}_SE3_{tz}_080000-082100_{rate:g}Hz_20260401.csv'


def write(tmp_path, data, filename=None):
    path = tmp_path / (filename or name())
    path.write_bytes(data)
    return path


def rows(result):
    return {r.quantity: r for r in result.results}


def scored(path, **options):
    t, signals, meta, notes = load_csv(path, capacity_mw=D, **options)
    result = score_run(t, signals, meta)
    result.notes = notes + result.notes
    return result


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The plain TSO file and its score (the values every variant must reproduce)."""
    t, columns = step_log()
    path = write(tmp_path_factory.mktemp('ref'), csv_bytes(t, columns))
    return t, columns, scored(path)


def same_scores(result, ref, tol=1e-9):
    got, want = rows(result), rows(ref)
    assert set(got) == set(want)
    for key in want:
        assert got[key].value == pytest.approx(want[key].value, abs=tol), key
        assert got[key].passed == want[key].passed, key


def test_reference_log_fails_up_as_the_requirement_says(reference):
    _t, _c, ref = reference
    q = rows(ref)
    # 0.94 * 3 MW; noise mean over 1500 samples and 0.01 MW rounding: well below 5 mW.
    assert q['dP_ss_up'].value == pytest.approx(2.82, abs=0.005)
    assert q['dP_ss_down'].value == pytest.approx(-3.0, abs=0.005)
    assert (q['dP_ss_up'].passed, q['dP_ss_down'].passed) == (False, True)
    assert ref.evaluable and ref.passed is False
    assert not [n for n in ref.notes if 'implausible' in n]


# --- A. hostile bytes: one InputError naming file, line and column --------------------------

def test_constant_csv_is_an_input_error_not_zero_division(tmp_path, capsys):
    # Every record the same (DateTime included): ZeroDivisionError in event detection before.
    lines = ['DateTime,InsAcPow,GridFreq'] + ['20260101T000000.000,10.0,50.0'] * 300
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match=r'line 3, column DateTime: 20260101T000000.000 is not '
                                         r'after the previous record \(20260101T000000.000, '
                                         r'line 2\)'):
        load_csv(path, capacity_mw=D)
    assert main(['score', str(path), '--capacity', '3']) == 2
    err = capsys.readouterr().err
    assert str(path) in err and 'Traceback' not in err and len(err.splitlines()) == 1


def test_constant_values_with_increasing_time_is_an_input_error(tmp_path):
    lines = ['DateTime,InsAcPow,GridFreq'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(300)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match='no step from 50.0 to 49.95 Hz'):
        load_csv(path, capacity_mw=D)


def test_five_megabyte_field_is_refused_naming_line_and_column(tmp_path):
    t, columns = step_log()
    data = csv_bytes(t[:100], {k: v[:100] for k, v in columns.items()}).split(b'\r\n')
    parts = data[7].split(b',')
    parts[1] = b'9' * 5_000_000
    data[7] = b','.join(parts)
    path = write(tmp_path, b'\r\n'.join(data))
    with pytest.raises(InputError, match=r'line 8, column InsAcPow: field of 5000000 '
                                         r'characters, expected at most 256'):
        read_tso_csv(path)


def test_non_utf8_byte_in_a_record_names_line_and_column(tmp_path):
    t, columns = step_log()
    data = csv_bytes(t[:100], {k: v[:100] for k, v in columns.items()}).split(b'\r\n')
    data[41] = data[41][:-3] + b'\xe9' + data[41][-2:]  # in the last field
    path = write(tmp_path, b'\r\n'.join(data))
    with pytest.raises(InputError, match=rf'{path.name}, line 42, column CalcBaseline: byte '
                                         r'0xe9 is not UTF-8'):
        read_tso_csv(path)


def test_cp1252_units_row_is_read_with_a_note(tmp_path, reference):
    # Windows loggers write the units row in cp1252 (the degree sign of BladeAng).
    t, columns, ref = reference
    columns = dict(columns, BladeAng=np.full(len(t), 12.5))
    units = {'InsAcPow': 'MW', 'GridFreq': 'Hz', 'ApplFreqSig': 'Hz', 'BladeAng': 'deg'}
    data = csv_bytes(t, columns, units=units).replace(b',deg', b',\xb0', 1)
    path = write(tmp_path, data)
    result = scored(path)
    same_scores(result, ref)
    assert 'line 2: not UTF-8, read as Windows-1252 (cp1252) text' in result.notes
    assert read_tso_csv(path).units['BladeAng'] == '\u00b0'


def test_duplicated_power_column_is_refused_naming_both(tmp_path):
    # Before: the last InsAcPow silently won.
    lines = ['DateTime,InsAcPow,GridFreq,ApplFreqSig,InsAcPow'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0,50.0,12.0' for i in range(300)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match=r"line 1: column 'InsAcPow' appears twice \(columns 2 "
                                         r"and 5\)"):
        read_tso_csv(path)


def test_utf8_bom_is_accepted(tmp_path, reference):
    t, columns, ref = reference
    result = scored(write(tmp_path, csv_bytes(t, columns, bom=True)))
    same_scores(result, ref)
    assert any('byte-order mark' in n for n in result.notes)


@pytest.mark.parametrize('cell,message', [
    ('inf', "'inf' is not a finite number"),
    ('1e400', "'1e400' is not a finite number"),
    ('1_000', "'1_000' is not a finite number"),
    ('0x1F', "'0x1F' is not a finite number"),
    ('\u0661\u0662', "is not a finite number"),  # Arabic-Indic digits: float() takes them
    ('30,5', "'30,5' is not a finite number"),   # ',' decimals only in ';' files
])
def test_odd_numbers_name_line_and_column(tmp_path, cell, message):
    lines = ['DateTime,InsAcPow,GridFreq'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(30)]
    lines[12] = f'20260101T000001.100,{cell},50.0' if ',' not in cell else \
        f'20260101T000001.100,"{cell}",50.0'
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match=rf'line 13, column InsAcPow: .*{message}'):
        read_tso_csv(path)


def test_nan_text_is_a_blank_and_a_blank_is_not_evaluable(tmp_path, reference):
    t, columns, _ref = reference
    data = csv_bytes(t, columns).split(b'\r\n')
    parts = data[20000].split(b',')
    parts[1] = b'NaN'
    data[20000] = b','.join(parts)
    result = scored(write(tmp_path, b'\r\n'.join(data)))
    assert not result.evaluable and result.passed is False
    assert any('power: 1 samples are NaN or missing' in n for n in result.notes)


def test_truncated_last_record_is_dropped_with_a_note(tmp_path, reference):
    t, columns, ref = reference
    data = csv_bytes(t, columns)
    cut = data[:-12]  # a logger cut off mid-record: no line end
    result = scored(write(tmp_path, cut))
    assert any('incomplete last record' in n and 'dropped' in n for n in result.notes)
    same_scores(result, ref, tol=0.002)


# --- C. messy but legitimate logs ---------------------------------------------------------

def test_semicolon_file_with_comma_decimals(tmp_path, reference):
    t, columns, ref = reference
    result = scored(write(tmp_path, csv_bytes(t, columns, delimiter=';', decimal=',')))
    same_scores(result, ref)
    assert any("';'-delimited" in n for n in result.notes)
    # '.' decimals in a ';' file read the same.
    same_scores(scored(write(tmp_path, csv_bytes(t, columns, delimiter=';'), name(resource='G2'))),
                ref)


def test_thousands_separator_is_refused(tmp_path):
    lines = ['DateTime;InsAcPow;GridFreq'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00;10,0;50,0' for i in range(30)]
    lines[5] = '20260101T000000.400;1.030,5;50,0'
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match=r"line 6, column InsAcPow: '1.030,5' is not a finite "
                                         r"number \(expected ',' or '.' decimals"):
        read_tso_csv(path)


def test_units_row_in_mw_and_in_kw(tmp_path, reference):
    t, columns, ref = reference
    units = {'InsAcPow': 'MW', 'GridFreq': 'Hz', 'ApplFreqSig': 'Hz', 'CalcBaseline': 'MW'}
    same_scores(scored(write(tmp_path, csv_bytes(t, columns, units=units))), ref)
    kw = {'InsAcPow': 1000.0, 'CalcBaseline': 1000.0}
    kunits = dict(units, InsAcPow='kW', CalcBaseline='[kW]')
    result = scored(write(tmp_path, csv_bytes(t, columns, units=kunits, scale=kw,
                                              digits={'InsAcPow': 0, 'CalcBaseline': 0}),
                          name(resource='G2')))
    same_scores(result, ref)
    assert any('InsAcPow in kW (units row): read as MW' in n for n in result.notes)


def test_kw_without_units_row_needs_the_option_never_a_guess(tmp_path, reference):
    t, columns, ref = reference
    kw = {'InsAcPow': 1000.0, 'CalcBaseline': 1000.0}
    path = write(tmp_path, csv_bytes(t, columns, scale=kw,
                                     digits={'InsAcPow': 0, 'CalcBaseline': 0}))
    with pytest.raises(InputError, match=r'InsAcPow median 3\d{4}\.\d MW is larger than any '
                                         r'hydro unit.*--power-unit kW'):
        load_csv(path, capacity_mw=D)
    result = scored(path, power_unit='kW')
    same_scores(result, ref)
    assert any('InsAcPow in kW (option)' in n for n in result.notes)
    units = {'InsAcPow': 'MW'}
    path = write(tmp_path, csv_bytes(t, columns, units=units), name(resource='G2'))
    with pytest.raises(InputError, match='units row gives InsAcPow in MW, the option says kW'):
        load_csv(path, capacity_mw=D, power_unit='kW')


def test_unknown_unit_of_a_scored_column_names_line_and_column(tmp_path, reference):
    t, columns, _ref = reference
    path = write(tmp_path, csv_bytes(t[:50], {k: v[:50] for k, v in columns.items()},
                                     units={'InsAcPow': 'MVA'}))
    with pytest.raises(InputError, match=r"line 2, column InsAcPow: unit 'MVA', expected MW or "
                                         r"kW"):
        read_tso_csv(path)


def test_missing_calc_baseline_scores_the_same(tmp_path, reference):
    t, columns, ref = reference
    without = {k: v for k, v in columns.items() if k != 'CalcBaseline'}
    same_scores(scored(write(tmp_path, csv_bytes(t, without))), ref)
    blank = dict(columns, CalcBaseline=np.full(len(t), np.nan))
    same_scores(scored(write(tmp_path, csv_bytes(t, blank), name(resource='G2'))), ref)


@pytest.mark.parametrize('start,change', [
    (datetime(2026, 10, 25, 0, 50, tzinfo=timezone.utc), 'autumn'),  # 02:50 CEST -> CET
    (datetime(2026, 3, 29, 0, 50, tzinfo=timezone.utc), 'spring'),   # 01:50 CET -> CEST
])
def test_cet_wall_clock_across_a_summer_time_switch_stays_monotonic(tmp_path, reference,
                                                                    start, change):
    t, columns, ref = reference
    zone = ZoneInfo('CET')
    path = write(tmp_path, csv_bytes(t, columns, start=start, zone=zone), name('CET'))
    log = read_tso_csv(path)
    # Wall clock jumps by -1 h (autumn) or +1 h (spring); the time read does not.
    assert np.max(np.abs(log.t - t)) < 1e-6
    assert log.start == start
    assert any('summer-time switch in CET' in n for n in log.notes)
    same_scores(scored(path), ref)


def test_utc_file_with_a_clock_going_back_an_hour_is_refused(tmp_path, reference):
    t, columns, _ref = reference
    start = datetime(2026, 10, 25, 0, 50, tzinfo=timezone.utc)
    path = write(tmp_path, csv_bytes(t, columns, start=start, zone=ZoneInfo('CET')),
                 name('UTC'))
    # 02:59:59.960 CEST (record 14999, line 15001) is followed by 02:00:00.000 CET.
    with pytest.raises(InputError, match=r'line 15002, column DateTime: 20261025T020000.000 is '
                                         r'not after the previous record \(20261025T025959.960, '
                                         r'line 15001\).*'
                                         r'summer-time switch\? the file name says UTC'):
        read_tso_csv(path)


def test_time_zones_fixed_offsets_and_the_option(tmp_path, reference):
    t, columns, ref = reference
    plus2 = timezone(timedelta(hours=2))
    path = write(tmp_path, csv_bytes(t, columns, zone=plus2), name('UTC+02:00'))
    log = read_tso_csv(path)
    assert log.start == START and np.max(np.abs(log.t - t)) < 1e-6
    plain = write(tmp_path, csv_bytes(t, columns, zone=plus2), 'field_log.csv')
    assert read_tso_csv(plain, tz='UTC+2').start == START
    assert any('DateTime read as UTC' in n for n in read_tso_csv(plain).notes)
    # The option overrides the name (a logger on CET all year, no summer time), said in notes.
    log = read_tso_csv(path, tz='UTC+01:00')
    assert log.start == START + timedelta(hours=1)
    assert 'DateTime read in time zone UTC+01:00 as asked; the file name says UTC+02:00' \
        in log.notes
    bad = write(tmp_path, csv_bytes(t[:30], {k: v[:30] for k, v in columns.items()}),
                name('Mars'))
    with pytest.raises(InputError, match=r"time zone 'Mars': expected UTC, UTC\+hh:mm, CET"):
        read_tso_csv(bad)


def test_dropped_samples_are_tolerated_and_scored_on_the_time_stamps(tmp_path, reference):
    t, columns, ref = reference
    rng = np.random.default_rng(7)
    drop = np.zeros(len(t), dtype=bool)
    drop[rng.choice(np.arange(10, len(t) - 10, 3), 600, replace=False)] = True  # isolated
    keep = ~drop
    result = scored(write(tmp_path, csv_bytes(t[keep], {k: v[keep] for k, v in
                                                        columns.items()})))
    assert result.evaluable
    assert any('600 records missing in 600 gaps (longest 0.080 s)' in n for n in result.notes)
    # Means over ~1480 of 1500 samples of the same noisy levels: within 2 mW of the reference.
    same_scores(result, ref, tol=0.002)


def test_gap_over_one_second_is_still_not_evaluable(tmp_path, reference):
    t, columns, _ref = reference
    keep = (t < 700.0) | (t > 701.5)
    result = scored(write(tmp_path, csv_bytes(t[keep], {k: v[keep] for k, v in
                                                        columns.items()})))
    assert not result.evaluable and result.passed is False
    assert any('gap of 1.56 s' in n for n in result.notes)


@pytest.mark.parametrize('drift', [+0.002, -0.002])
def test_clock_drift_is_scored_on_the_actual_interval(tmp_path, reference, drift):
    t, columns, ref = reference
    stretched = t * (1 + drift)  # the logger's interval 0.2 % off its nominal 25 Hz
    result = scored(write(tmp_path, csv_bytes(stretched, columns)))
    assert any(f'{drift * 100:+.2f} % off the 25 Hz of the file name' in n
               for n in result.notes)
    # Same samples, holds 0.2 % longer: the 60 s windows hold 1497-1503 of the same levels.
    same_scores(result, ref, tol=0.002)


def test_header_period_differing_from_the_name_is_refused(tmp_path):
    lines = ['DateTime40,InsAcPow40,GridFreq25'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(30)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode(), name(test='Sine40'))
    with pytest.raises(InputError, match=r'line 1, column 3 \(GridFreq25\): header period 25 '
                                         r'differs from DateTime40'):
        read_tso_csv(path)


def test_cli_score_takes_the_reading_options(tmp_path, reference, capsys):
    t, columns, _ref = reference
    kw = {'InsAcPow': 1000.0, 'CalcBaseline': 1000.0}
    path = write(tmp_path, csv_bytes(t, columns, scale=kw,
                                     digits={'InsAcPow': 0, 'CalcBaseline': 0}))
    js = tmp_path / 'r.json'
    assert main(['score', str(path), '--capacity', '3', '--power-unit', 'kW',
                 '--json', str(js)]) == 0
    out = capsys.readouterr().out
    assert 'fcr-n-step' in out and 'FAIL' in out and 'InsAcPow in kW (option)' in out


def test_wall_clock_time_skipped_by_the_spring_switch_is_refused(tmp_path):
    # 29 March 2026, CET: 02:00-03:00 does not exist (clocks go from 02:00 to 03:00 CEST).
    lines = ['DateTime,InsAcPow,GridFreq'] + [
        f'20260329T0230{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(30)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode(), name('CET'))
    with pytest.raises(InputError, match=r'line 2, column DateTime: 20260329T023000 does not '
                                         r'exist in CET \(skipped by the switch to summer time\)'):
        read_tso_csv(path)


def test_quoted_fields_and_lf_records_read_as_the_plain_file(tmp_path, reference):
    t, columns, ref = reference
    text = csv_bytes(t, columns, newline='\n').decode()
    head, rest = text.split('\n', 1)
    quoted = ','.join(f'"{h}"' for h in head.split(',')) + '\n' + rest
    same_scores(scored(write(tmp_path, quoted.encode())), ref)


def test_too_many_columns_are_refused(tmp_path):
    header = 'DateTime,InsAcPow,GridFreq' + ',x' * 2000
    lines = [header] + [f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(30)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match='line 1: 2003 columns, expected at most 1000'):
        read_tso_csv(path)


def test_record_without_time_stamp_is_not_taken_for_a_units_row(tmp_path):
    lines = ['DateTime,InsAcPow,GridFreq', ',10.0,50.0'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,50.0' for i in range(1, 30)]
    path = write(tmp_path, ('\r\n'.join(lines) + '\r\n').encode())
    with pytest.raises(InputError, match=r"line 2, column DateTime: '': expected "
                                         r"YYYYMMDDThhmmss.nnn"):
        read_tso_csv(path)


def _cell_by_cell(t, columns, start, period_s=0.0, decimals=None):
    """The writer's rule one cell at a time (its form before issue 22 made it row-wise)."""
    decimals = decimals or {}
    suffix = f'{period_s:g}' if period_s else ''
    lines = [','.join([f'DateTime{suffix}'] + [f'{n}{suffix}' for n in columns])]
    for i, x in enumerate(t):
        stamp = start + timedelta(seconds=float(x))
        cells = [stamp.strftime('%Y%m%dT%H%M%S.') + f'{stamp.microsecond // 1000:03d}']
        for n, values in columns.items():
            v = values[i]
            cells.append('' if not np.isfinite(v) else f'{v:.{decimals.get(n, 6)}f}')
        lines.append(','.join(cells))
    return ('\r\n'.join(lines) + '\r\n').encode('ascii')


@pytest.mark.parametrize('start', [START, datetime(2026, 1, 1, tzinfo=timezone.utc),
                                   datetime(2026, 3, 29, 0, 59, 59, 995000,
                                            tzinfo=ZoneInfo('Europe/Stockholm'))])
def test_the_writer_writes_what_the_cell_by_cell_rule_writes(tmp_path, start):
    # Non-finite cells blank, -0.0, rounding halves, integers and booleans, a per-column digit
    # count, sample times that are not whole milliseconds, a long run across midnight and a
    # summer-time date (the wall-clock fields are kept, as timedelta arithmetic keeps them).
    rng = np.random.default_rng(3)
    n = 9000
    t = np.concatenate([[0.0, 0.0004, 0.0015, 0.0999999999], np.arange(4496) * 0.01,
                        np.arange(n - 4500) * 0.01 + 86390.0])
    a = rng.normal(0, 100, n)
    a[[1, 5, 9]] = [np.nan, np.inf, -np.inf]
    a[[2, 3, 4]] = [-0.0, 0.125, -2.675]
    columns = {'InsAcPow': a, 'GridFreq': 50 + rng.normal(0, 0.05, n),
               'PerfModeUp': (np.arange(n) % 3 == 0), 'Count': np.arange(n)}
    decimals = {'InsAcPow': 2, 'GridFreq': 3, 'PerfModeUp': 0}
    path = write_tso_csv(tmp_path / 'log.csv', t, columns, start, 10.0, decimals)
    assert path.read_bytes() == _cell_by_cell(t, columns, start, 10.0, decimals)
    empty = write_tso_csv(tmp_path / 'empty.csv', np.array([]), {'InsAcPow': np.array([])})
    assert empty.read_bytes() == _cell_by_cell([], {'InsAcPow': []}, DEFAULT_START)
