"""
Fuzzing the CSV import (issue 7 item 7): random bytes and random mutations of a valid TSO file
(truncation, extra columns, blank cells, odd numbers, other delimiters, lines dropped or
repeated, a BOM, flipped bytes) end in a result or in one clear InputError naming the file,
never another exception. Small examples, bounded ``max_examples``, no deadline: a few seconds.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kaplan_fcr_ros.bag import tso_csv
from kaplan_fcr_ros.bag.tso_csv import read_tso_csv
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.recordings import load_csv
from kaplan_fcr_ros.evaluation.results import TestResult
from kaplan_fcr_ros.evaluation.score import score_run

NAME = 'G1_Fcrn_Sine10_SE3_UTC_080000-080100_10Hz_20260401.csv'
FUZZ = settings(max_examples=120, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def valid_lines():
    """A 60 s FCR-N sine log, period 10 s, 10 Hz: 6 periods, scores as one sine period."""
    t = np.arange(600) * 0.1
    f = 50.0 + 0.1 * np.sin(2 * np.pi * t / 10.0)
    p = 30.0 - 2.5 * np.sin(2 * np.pi * t / 10.0 - 0.5)
    lines = ['DateTime10,InsAcPow10,GridFreq10,ApplFreqSig10,CalcBaseline10']
    for x, fx, px in zip(t, f, p):
        s = int(round(x * 10))
        lines.append(f'20260401T0800{s // 10:02d}.{s % 10}00,{px:.2f},{fx:.3f},{fx:.3f},30.00')
    return lines


VALID = valid_lines()


def outcome(path):
    """Load and score; returns the result, or the InputError (any other exception fails)."""
    try:
        t, signals, meta, _notes = load_csv(path, capacity_mw=3.0)
        result = score_run(t, signals, meta)
    except InputError as exc:
        message = str(exc)
        assert str(path) in message and 'Traceback' not in message
        assert len(message) < 600, message
        return exc
    assert isinstance(result, TestResult)
    result.to_dict()  # serialisable
    return result


def test_the_unmutated_file_scores(tmp_path):
    path = tmp_path / NAME
    path.write_bytes(('\r\n'.join(VALID) + '\r\n').encode())
    result = outcome(path)
    assert isinstance(result, TestResult) and result.evaluable, result.notes
    (row,) = result.sine
    # Power lags the frequency's negative by 0.5 rad: phase -28.6 deg; 2.5 MW amplitude.
    assert row['amplitude_mw'] == pytest.approx(2.5, abs=0.01)


@FUZZ
@given(data=st.binary(max_size=3000))
def test_random_bytes(tmp_path, data):
    path = tmp_path / NAME
    path.write_bytes(data)
    outcome(path)


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_after_a_valid_header(tmp_path, data):
    path = tmp_path / NAME
    path.write_bytes(('\r\n'.join(VALID[:50]) + '\r\n').encode() + data)
    outcome(path)


ODD = ['', ' ', 'nan', 'NaN', 'inf', '-inf', '1e400', '-1e-400', '1e308', '0x10', '1_0',
       '--1', '.', '+', 'e5', '1,5', '"1.5"', '"', '\x00', '\u00e9', '\u0661', '9' * 300,
       '50.000', '0', '-0', '45', '55.001', '1e9', '-1e9', '49.9', '50.1',
       '20260401T080000.000', '2026-04-01 08:00:00', ';', ',,']


def mutate(lines, ops, rng):
    lines = list(lines)
    for op, a, b in ops:
        if not lines:
            break
        i = a % len(lines)
        if op == 'truncate_lines':
            lines = lines[: max(1, i)]
        elif op == 'drop':
            del lines[i]
        elif op == 'repeat':
            lines.insert(i, lines[i])
        elif op == 'swap':
            j = b % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 'extra_column':
            lines[i] = lines[i] + ',' + ODD[b % len(ODD)]
        elif op == 'extra_column_all':
            lines = [x + (',Extra' if k == 0 else ',1.0') for k, x in enumerate(lines)]
        elif op == 'blank_cell' or op == 'odd_cell':
            cells = lines[i].split(',')
            cells[b % len(cells)] = '' if op == 'blank_cell' else ODD[rng.integers(len(ODD))]
            lines[i] = ','.join(cells)
        elif op == 'delimiter':
            lines = [x.replace(',', ';') for x in lines]
        elif op == 'delimiter_one':
            lines[i] = lines[i].replace(',', ';')
        elif op == 'decimal_comma':
            lines = [x.replace(',', ';').replace('.', ',') for x in lines]
        elif op == 'header':
            lines[0] = ODD[b % len(ODD)] + lines[0][b % 12:]
        elif op == 'units_row':
            lines.insert(1, ',' + ','.join(['MW', 'Hz', 'Hz', ODD[b % len(ODD)]]))
    return lines


OPS = st.lists(st.tuples(st.sampled_from(
    ['truncate_lines', 'drop', 'repeat', 'swap', 'extra_column', 'extra_column_all',
     'blank_cell', 'odd_cell', 'delimiter', 'delimiter_one', 'decimal_comma', 'header',
     'units_row']), st.integers(0, 10_000), st.integers(0, 10_000)), min_size=1, max_size=4)


@FUZZ
@given(ops=OPS, seed=st.integers(0, 2 ** 16), cut=st.integers(0, 40_000),
       newline=st.sampled_from(['\r\n', '\n', '\r']), bom=st.booleans(),
       flip=st.one_of(st.none(), st.tuples(st.integers(0, 40_000), st.integers(0, 255))))
def test_mutations_of_a_valid_file(tmp_path, ops, seed, cut, newline, bom, flip):
    rng = np.random.default_rng(seed)
    data = (newline.join(mutate(VALID, ops, rng)) + newline).encode()
    if cut % 3 == 0:
        data = data[: cut % (len(data) + 1)]  # a logger cut off anywhere
    if flip is not None and data:
        k = flip[0] % len(data)
        data = data[:k] + bytes([flip[1]]) + data[k + 1:]
    if bom:
        data = b'\xef\xbb\xbf' + data
    path = tmp_path / NAME
    path.write_bytes(data)
    outcome(path)


def step_lines():
    """The 2025 FCR-N step sequence at 5 Hz with a proportional response (3 MW at 0.1 Hz)."""
    from kaplan_fcr_ros.signals.sequences import fcr_n_step
    sig = fcr_n_step()
    t, f = sig.t[::20], sig.f[::20]
    p = 30.0 + 3.0 * np.clip((50.0 - f) / 0.1, -1, 1)
    lines = ['DateTime,InsAcPow,GridFreq']
    for x, fx, px in zip(t, f, p):
        s = int(round(x * 10))
        stamp = f'20260401T{8 + s // 36000:02d}{s // 600 % 60:02d}{s // 10 % 60:02d}.{s % 10}00'
        lines.append(f'{stamp},{px:.2f},{fx:.3f}')
    return lines


STEP = step_lines()
STEP_NAME = 'G1_Fcrn_Step_SE3_UTC_080000-082100_5Hz_20260401.csv'


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(ops=st.lists(st.tuples(st.sampled_from(
    ['truncate_lines', 'drop', 'repeat', 'swap', 'blank_cell', 'odd_cell', 'extra_column']),
    st.integers(0, 10_000), st.integers(0, 10_000)), min_size=1, max_size=3),
    seed=st.integers(0, 2 ** 16))
def test_mutations_of_a_step_log(tmp_path, ops, seed):
    # Event detection and Requirement 1 over mutated records: a result or an InputError.
    # (At 5 Hz the unmutated log is not evaluable until the coverage slack follows the
    # sample interval, issue 8 item 1; the detection of its events is exercised either way.)
    data = ('\r\n'.join(mutate(STEP, ops, np.random.default_rng(seed))) + '\r\n').encode()
    path = tmp_path / STEP_NAME
    path.write_bytes(data)
    outcome(path)


# -- The whole-file way equals the field-by-field way (issue 22) -------------------------------

def _read_both(path):
    """read_tso_csv as it is (plain files read whole) and with every file read field by
    field; each as ``('log', t, columns, line_numbers, notes)`` or ``('error', message)``."""
    def read():
        try:
            log = read_tso_csv(path)
        except InputError as exc:
            return 'error', str(exc)
        return ('log', log.t.tolist(), {k: v.tolist() for k, v in log.columns.items()},
                np.asarray(log.lines).tolist(), log.notes, log.start)
    whole = read()
    plain = tso_csv._plain_records
    tso_csv._plain_records = lambda rows, width: None
    try:
        by_field = read()
    finally:
        tso_csv._plain_records = plain
    return whole, by_field


def _same(a, b):
    # NaN == NaN here: the lists compare by repr, which writes every float exactly
    return repr(a) == repr(b)


def test_the_plain_file_is_read_whole_and_as_field_by_field(tmp_path, monkeypatch):
    path = tmp_path / NAME
    path.write_bytes(('\r\n'.join(VALID) + '\r\n').encode())
    taken = []
    plain = tso_csv._plain_records
    monkeypatch.setattr(tso_csv, '_plain_records',
                        lambda rows, width: taken.append(plain(rows, width)) or taken[-1])
    whole, by_field = _read_both(path)
    assert taken and taken[0] is not None  # the whole-file way was taken, not declined
    assert whole[0] == 'log' and _same(whole, by_field)


#: More fields Python's float reads and the format refuses or reads otherwise.
ODD_FLOATS = ODD + ['-nan', '+nan', 'NAN', 'infinity', '-Infinity', ' 1.5 ', '\t2', '1e-320']


@FUZZ
@given(ops=OPS, seed=st.integers(0, 2 ** 16),
       newline=st.sampled_from(['\r\n', '\n']), odd=st.sampled_from(ODD_FLOATS),
       where=st.integers(0, 10_000))
def test_mutations_read_alike_whole_and_field_by_field(tmp_path, ops, seed, newline, odd,
                                                       where):
    # The same result, or the same error, whichever way the records are read.
    rng = np.random.default_rng(seed)
    lines = mutate(VALID, ops, rng)
    if len(lines) > 1:  # one odd time stamp or field more
        i = 1 + where % (len(lines) - 1)
        cells = lines[i].split(',')
        cells[where % len(cells)] = odd
        lines[i] = ','.join(cells)
    path = tmp_path / NAME
    path.write_bytes((newline.join(lines) + newline).encode())
    whole, by_field = _read_both(path)
    assert _same(whole, by_field), (whole[:2], by_field[:2])


@pytest.mark.parametrize('stamp', ['20260229T080000.100', '20261301T080000.100',
                                   '20260401T240000.100', '20260401T086000.100',
                                   '20260401T080060.100', '00000401T080000.100',
                                   '18990401T080000.100', '20260401T080000.', '20260401 080000.1',
                                   '20260401T080000.1000000', '2026040xT080000.100',
                                   '20260401T080000.10', '20260401T080000'])
def test_odd_time_stamps_read_alike_whole_and_field_by_field(tmp_path, stamp):
    lines = list(VALID)
    lines[5] = stamp + lines[5][lines[5].index(','):]
    path = tmp_path / NAME
    path.write_bytes(('\r\n'.join(lines) + '\r\n').encode())
    whole, by_field = _read_both(path)
    assert _same(whole, by_field), (whole[:2], by_field[:2])


@pytest.mark.parametrize('cell', ODD_FLOATS)
def test_odd_fields_read_alike_whole_and_field_by_field(tmp_path, cell):
    lines = list(VALID)
    cells = lines[7].split(',')
    cells[2] = cell  # GridFreq10 of one record
    lines[7] = ','.join(cells)
    path = tmp_path / NAME
    path.write_bytes(('\r\n'.join(lines) + '\r\n').encode())
    whole, by_field = _read_both(path)
    assert _same(whole, by_field), (whole[:2], by_field[:2])


@pytest.mark.parametrize('stamp', ['20260401T080000.200xyz', '20260401T080000.2 ',
                                   '20260401T080000.200'])
def test_a_log_of_time_stamps_alone_reads_alike_whole_and_field_by_field(tmp_path, stamp):
    # A lone DateTime column has no comma to end its stamps: a longer second stamp was read
    # by its first 19 characters whole (a log), and refused field by field.
    path = tmp_path / NAME
    path.write_text(f'DateTime10\r\n20260401T080000.100\r\n{stamp}\r\n'
                    '20260401T080000.300\r\n')
    whole, by_field = _read_both(path)
    assert _same(whole, by_field), (whole[:2], by_field[:2])
