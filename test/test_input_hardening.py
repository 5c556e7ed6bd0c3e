"""
Issue 7: programme YAML of the wrong types, export-csv names that never collide or escape
--out, prequal's progress and exit codes, and a hypothesis fuzz over unit YAML, --set and
programme YAML (a result or a clear InputError, never another exception).
"""

import json
import math
import re
import string
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OK, InputError
from kaplan_fcr_ros.prequal.programme import load_programme
from kaplan_fcr_ros.unit_config import SCHEMA, UnitConfig, parse_set

from conftest import reuse_first_result


def programme(tmp_path, text):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    return path


GOOD = '{test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.04}'


@pytest.mark.parametrize('text,expected', [
    ('tests: 5\n', 'non-empty list under "tests"'),
    ('tests: []\n', 'non-empty list under "tests"'),
    ('- 1\n', 'non-empty list under "tests"'),
    ('tests: [fcr-n-step]\n', "test 1: expected a mapping of test keys, got 'fcr-n-step'"),
    ('tests: [{test: 5, initial_gv: 0.6, droop: 0.04}]\n', 'test 1: test is 5'),
    ('tests: [{test: fcr-n-step, initial_gv: high, droop: 0.04}]\n',
     "test 1: initial_gv is 'high', expected a number"),
    ('tests: [{test: fcr-n-step, initial_gv: .nan, droop: 0.04}]\n',
     'test 1: initial_gv is nan pu, expected 0 to 1 pu'),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6, droop: [1]}]\n', 'test 1: droop is [1]'),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6, droop: 4}]\n',
     'test 1: droop is 4 pu, expected 0.0001 to 1 pu'),
    (f'tests: [{GOOD}, {{test: fcr-d-up-ramp, initial_gv: 0.6, droop: 0.04, '
     'fcr_n_droop: x}]\n', "test 2: fcr_n_droop is 'x'"),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6, droop: 0.04, endurance: maybe}]\n',
     "endurance is 'maybe', expected true or false"),
    ('tests: [{test: fcr-n-sine, initial_gv: 0.6, droop: 0.04, periods: 10}]\n',
     'fcr-n-sine needs a list of periods (s), got 10'),
    ('tests: [{test: fcr-n-sine, initial_gv: 0.6, droop: 0.04, periods: [10, .inf]}]\n',
     'a period is inf s, expected 1 to 1000 s'),
    ('tests: [{test: fcr-n-sine, initial_gv: 0.6, droop: 0.04, periods: [1.0e+9]}]\n',
     'a period is 1e+09 s, expected 1 to 1000 s'),
    ('tests: [{test: fcr-n-sine, initial_gv: 0.6, droop: 0.04, periods: [ten]}]\n',
     "a period is 'ten', expected a number"),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6, droop: 0.04, periods: [10]}]\n',
     'periods given for fcr-n-step'),
    ('tests: [{test: "replay:x.csv", initial_gv: 0.6, droop: 0.04}]\n',
     'replay is not a prequalification test'),
    (f'tests: [{{id: "../../x", test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.04}}]\n',
     "id is '../../x', expected letters, digits"),
    (f'tests: [{{id: 1, {GOOD[1:]}, {{id: 1, {GOOD[1:]}]\n',
     'test 2: id 1 is already used by test 1'),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6, droop: 0.04, load: {a: 1}}]\n',
     "load is {'a': 1}, expected a word"),
    ('name: [1]\ntests: [' + GOOD + ']\n', 'name is [1], expected a word'),
    ('tests: [{test: fcr-n-step, initial_gv: 0.6}]\n', 'test 1: missing droop'),
])
def test_programme_of_the_wrong_types_is_named(tmp_path, capsys, text, expected):
    path = programme(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_programme(path)
    assert expected in str(info.value) and str(path) in str(info.value)
    # ... and through the CLI: one line, exit 2, nothing written
    assert main(['prequal', '--programme', str(path), '--out', str(tmp_path / 'o')]) == \
        EXIT_INPUT
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'o').exists()


def test_study_programme_still_loads():
    name, entries = load_programme()
    assert name == 'study' and len(entries) == 14  # the study's 14 entries, 32 runs
    assert sum(len(e.get('periods', [0])) for e in entries) == 32


def test_prequal_progress_and_strict_exit(tmp_path, capsys, monkeypatch):
    # The study programme's test 32 (FCR-D up combination ramp at Y0 0.70): it fails
    # Requirements 4 and 1b, which have no reduction factor (its results.json), so the product
    # does not prequalify: 0 without --strict and 1 with it.
    import kaplan_fcr_ros.prequal.programme as prog
    path = programme(tmp_path, 'name: one\ntests: [{id: 32, test: fcr-d-up-ramp, '
                               'initial_gv: 0.70, droop: 0.08, fcr_n_droop: 0.04}]\n')
    # The --strict call below gets the programme result of this first call (the same
    # programme, unit and edition: the same numbers) instead of simulating the 1 650 s ramp
    # again; what it tests is the CLI's gate on that result.
    ran = reuse_first_result(monkeypatch, prog, 'run_programme')
    assert main(['prequal', '--programme', str(path), '--out', str(tmp_path / 'a')]) == EXIT_OK
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    # The expected wall time up front, then counts (here the end of each phase).
    assert err[0].startswith('prequal one: 1 runs (') and 'expected wall time about' in err[0]
    assert any(re.search(r'simulated (\d+) of \1 steps \(100 %\)', line) for line in err), err
    assert any('writing 1 bags' in line for line in err)
    # the bags' end, then the report's (its figures drawn by the same workers)
    assert 'done in' in err[-3] and err[-2].startswith('prequal one: drawing the report')
    assert re.fullmatch(r'prequal one: report written, \d+ s in all', err[-1]), err[-3:]
    assert 'fcr-d-up    prequalified: no' in captured.out
    doc = json.loads((tmp_path / 'a' / 'results.json').read_text())
    assert doc['summary']['fcr-d-up']['prequalified'] is False
    # One ramp is no complete FCR-D up set: --strict exits 3 for an incomplete set before it
    # looks at the failed rows (docs/requirements.md, "A product's status"; core/status).
    assert main(['prequal', '--programme', str(path), '--strict',
                 '--out', str(tmp_path / 'b')]) == EXIT_INCOMPLETE
    assert len(ran) == 1  # the programme ran once


def test_prequal_progress_reports_counts_and_eta_while_simulating():
    from kaplan_fcr_ros.prequal.programme import Progress
    import io
    stream = io.StringIO()
    report = Progress('prequal t', stream=stream, every_s=0.0)
    report.simulation(0, 1000)
    report.simulation(250, 1000)
    report.simulation(1000, 1000)
    report.count('bags written:', 0, 4)
    report.count('bags written:', 1, 4)
    report.count('bags written:', 4, 4)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith('prequal t: simulated 250 of 1000 steps (25 %)')
    assert 'ETA' in lines[0] and 'ETA' not in lines[1]
    assert lines[2].startswith('prequal t: bags written: 1 of 4') and 'ETA' in lines[2]
    assert lines[3].startswith('prequal t: bags written: 4 of 4') and 'ETA' not in lines[3]
    assert len(lines) == 4


# --- export-csv: names by test and operating point, never overwritten, never outside --out

@pytest.fixture
def two_loads(cli_run):
    # The bags of `kaplan-fcr run fcr-n-sine:10 --load 0.7` and `--load 0.75` (each run once
    # per session, conftest.py; read only here).
    bags = [cli_run('fcr-n-sine:10', '--load', load)[0] for load in ('0.7', '0.75')]
    return sorted(bags, key=lambda p: p.name)


def test_export_of_two_bags_of_one_test_keeps_both(tmp_path, two_loads, capsys):
    out = tmp_path / 'csv'
    assert main(['export-csv', *map(str, two_loads), '--out', str(out), '--rate', '10']) == 0
    names = sorted(p.name for p in out.iterdir())
    # Before: both were studyunit_Fcrn_Sine10_SE3_UTC_..._20260101.csv, the second
    # overwrote the first.
    assert len(names) == 2
    assert {n.split('_20260101')[1] for n in names} == {'_Y0.7_Ep0.04.csv', '_Y0.75_Ep0.04.csv'}
    first = out / next(n for n in names if n.endswith('_Y0.7_Ep0.04.csv'))
    before = first.read_bytes()
    bag = next(b for b in two_loads if b.name.endswith('_Y0.7_Ep0.04'))
    assert main(['export-csv', str(bag), '--out', str(out), '--rate', '10']) == 0
    assert first.read_bytes() == before  # never overwritten: a second copy gets _2
    assert (out / first.name.replace('.csv', '_2.csv')).is_file()


def test_export_area_cannot_leave_out(tmp_path, two_loads, capsys):
    from kaplan_fcr_ros.bag.tso_csv import export_bag
    out = tmp_path / 'deep' / 'csv'
    assert main(['export-csv', str(two_loads[0]), '--out', str(out),
                 '--area', 'a/../../x']) == EXIT_INPUT
    assert "--area: 'a/../../x'" in capsys.readouterr().err
    # The library function sanitises the name part too: the file stays inside out_dir.
    path = export_bag(two_loads[0], out, 10, area='a/../../x')
    assert path.parent == out and '_ax_UTC_' in path.name
    assert sorted(p.name for p in tmp_path.rglob('*.csv')) == [path.name]


# --- the fuzz test -----------------------------------------------------------------------

def _schema_keys(schema=SCHEMA, prefix=''):
    for key, spec in schema.items():
        yield prefix + key
        if isinstance(spec, dict):
            yield from _schema_keys(spec, f'{prefix}{key}.')


KEYS = sorted({k.split('.')[-1] for k in _schema_keys()} | set(
    'unit waterway tests test initial_gv droop periods id'.split()))
scalars = (st.none() | st.booleans() | st.integers(-10**30, 10**30)
           | st.floats(allow_nan=True, allow_infinity=True)
           | st.text(string.printable, max_size=12) | st.sampled_from(KEYS))
trees = st.recursive(
    scalars,
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=5), children, max_size=4),
    max_leaves=25)


def _nest(flat):
    out = {}
    for dotted, value in flat.items():
        node, parts = out, dotted.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                break
        else:
            node.setdefault(parts[-1], value)
    return out


#: Unit-shaped documents: real dotted keys with values of any type (many are valid).
unit_like = st.dictionaries(st.sampled_from(sorted(_schema_keys())), scalars | trees,
                            max_size=6).map(_nest)
FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def _yaml_text(tree, raw):
    try:
        text = yaml.safe_dump(tree, sort_keys=False)
    except yaml.YAMLError:
        text = ''
    return text + raw  # a valid document, sometimes spoilt by raw text appended


@FUZZ
@given(tree=unit_like | trees, raw=st.text(max_size=20) | st.just(''))
def test_fuzz_unit_yaml_gives_a_unit_or_an_input_error(tmp_path_factory, tree, raw):
    path = tmp_path_factory.mktemp('fz') / 'u.yaml'
    path.write_text(_yaml_text({'unit': tree} if isinstance(tree, dict) and raw == ''
                               else tree, raw))
    try:
        unit = UnitConfig.load(path)
    except InputError:
        return
    assert isinstance(unit.to_yaml(), str) and unit.characteristic_path.is_absolute()


@FUZZ
@given(key=st.sampled_from(sorted(_schema_keys())) | st.text(max_size=10),
       value=st.text(max_size=12) | st.floats().map(repr) | st.sampled_from(
           ['{', '[', '*a', '&a', '!!python/object:os.system', 'nan', '1e999', 'true', '']))
def test_fuzz_set_gives_a_unit_or_an_input_error(key, value):
    try:
        unit = UnitConfig().with_overrides(parse_set([f'{key}={value}']))
    except InputError:
        return
    got = unit.get(key.strip())
    assert not isinstance(got, float) or math.isfinite(got)


@FUZZ
@given(entries=st.lists(st.dictionaries(st.sampled_from(
    ['id', 'test', 'initial_gv', 'droop', 'fcr_n_droop', 'endurance', 'periods', 'note',
     'load', 'bogus']), trees, max_size=6) | trees, max_size=3) | trees,
       raw=st.text(max_size=10) | st.just(''))
def test_fuzz_programme_gives_entries_or_an_input_error(tmp_path_factory, entries, raw):
    path = tmp_path_factory.mktemp('fp') / 'p.yaml'
    path.write_text(_yaml_text({'tests': entries}, raw))
    try:
        name, checked = load_programme(path)
    except InputError:
        return
    assert isinstance(name, str) and checked
    for entry in checked:
        assert 0.0 <= float(entry['initial_gv']) <= 1.0


def test_interrupted_prequal_says_and_writes_incomplete(tmp_path, capsys, monkeypatch):
    import kaplan_fcr_ros.prequal.programme as prog

    def interrupted(*_args, **_kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(prog, 'run_programme', interrupted)
    assert main(['prequal', '--out', str(tmp_path / 'p')]) == 3  # was 130
    assert 'prequal: incomplete (interrupted)' in capsys.readouterr().out
    doc = json.loads((tmp_path / 'p' / 'results.json').read_text())
    assert doc['status'] == 'incomplete' and doc['complete'] is False and doc['tests'] == []


# --- unit paths resolve against the file (or the command line) that set them ------------

def test_unit_paths_resolve_against_what_set_them(tmp_path, monkeypatch):
    from kaplan_fcr_ros.unit_config import DEFAULT_UNIT
    shipped = (DEFAULT_UNIT.parent / '../characteristics/synthetic_kaplan.npz').resolve()
    (tmp_path / 'chars').mkdir()
    (tmp_path / 'units').mkdir()
    (tmp_path / 'elsewhere').mkdir()
    own = tmp_path / 'chars' / 'own.npz'
    own.write_bytes(shipped.read_bytes())
    (tmp_path / 'units' / 'sets.yaml').write_text('unit:\n  characteristic: ../chars/own.npz\n')
    (tmp_path / 'units' / 'inherits.yaml').write_text('unit:\n  head_m: 33.0\n')
    monkeypatch.chdir(tmp_path / 'elsewhere')
    assert UnitConfig.load(tmp_path / 'units' / 'sets.yaml').characteristic_path == own
    inherits = UnitConfig.load(tmp_path / 'units' / 'inherits.yaml')
    assert inherits.characteristic_path == shipped  # was units/../characteristics/...: missing
    # A --set path is the user's: against the current directory.
    monkeypatch.chdir(tmp_path / 'chars')
    moved = inherits.with_overrides(parse_set(['unit.characteristic=own.npz']))
    assert moved.characteristic_path == own
    # unit show: absolute, so the printed file works from anywhere.
    shown = yaml.safe_load(moved.to_yaml())
    assert shown['unit']['characteristic'] == str(own) and shown['unit']['head_m'] == 33.0


def test_resolved_paths_and_unit_copies_stay_right_when_reused(tmp_path, monkeypatch):
    # resolve_path caches per value and absolute origin, to_dict copies without deepcopy
    # (both once per lane in simulate()): a relative origin still follows the current
    # directory, and a copy is the unit's own.
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    unit = UnitConfig({'unit': {'characteristic': 'c.npz'}}, base_dir='.')
    unit.origins['unit.characteristic'] = Path('.')  # relative: against the current folder
    monkeypatch.chdir(tmp_path / 'a')
    assert unit.characteristic_path == tmp_path / 'a' / 'c.npz'
    monkeypatch.chdir(tmp_path / 'b')
    assert unit.characteristic_path == tmp_path / 'b' / 'c.npz'
    absolute = UnitConfig({'unit': {'characteristic': 'c.npz'}}, base_dir=tmp_path / 'a')
    assert absolute.characteristic_path == absolute.characteristic_path == \
        tmp_path / 'a' / 'c.npz'
    first, second = unit.to_dict(), unit.to_dict()
    assert first == second == unit.data and first is not second
    first['unit']['characteristic'] = 'other.npz'
    first['governor']['stability']['gain'] = -1.0
    assert unit.get('unit.characteristic') == 'c.npz' and second == unit.data
    assert unit.get('governor.stability.gain') != -1.0
