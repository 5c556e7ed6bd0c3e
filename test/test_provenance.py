"""
Provenance of a result (kaplan_fcr_ros/provenance.py): input hashes, the software's commit,
simulation against field measurement, and the assumptions stated.
"""

import hashlib
import re
import subprocess
from pathlib import Path

import pytest

from kaplan_fcr_ros.evaluation.recordings import import_csv, load_bag, load_csv
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.provenance import (origin_of, provenance, requirement_9_range,
                                       sha256_input, software)
from kaplan_fcr_ros.unit_config import UnitConfig
from test_tso_csv import D, csv_bytes, step_log, write

ROOT = Path(__file__).resolve().parents[1]


def test_a_files_hash_is_the_sha256_of_its_bytes(tmp_path):
    path = tmp_path / 'log.csv'
    data = bytes(range(256)) * 20_000  # 5 MB: read in more than one chunk
    path.write_bytes(data)
    assert sha256_input(path) == hashlib.sha256(data).hexdigest()


def test_a_bags_hash_changes_when_one_byte_of_its_mcap_changes(tmp_path):
    bag = import_csv(write(tmp_path, csv_bytes(*step_log())), tmp_path / 'bag', capacity_mw=D)
    mcap = next(bag.glob('*.mcap'))
    before = sha256_input(bag)
    assert re.fullmatch('[0-9a-f]{64}', before)
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0x01
    mcap.write_bytes(bytes(data))
    assert sha256_input(bag) != before
    data[len(data) // 2] ^= 0x01  # back as it was: the same hash again
    mcap.write_bytes(bytes(data))
    assert sha256_input(bag) == before


def test_a_bags_hash_follows_the_documented_recipe(tmp_path):
    bag = import_csv(write(tmp_path, csv_bytes(*step_log())), tmp_path / 'bag', capacity_mw=D)
    digest = hashlib.sha256()
    files = sorted([*bag.glob('*.mcap'), *bag.glob('metadata.yaml')], key=lambda p: p.name)
    for f in files:
        data = f.read_bytes()
        digest.update(f.name.encode() + b'\0' + str(len(data)).encode() + b'\0' + data)
    (bag / 'notes.txt').write_text('not part of the bag')
    assert sha256_input(bag) == digest.hexdigest()


def test_a_folder_that_is_not_a_bag_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match='not a bag'):
        sha256_input(tmp_path)


def test_a_simulated_run_is_a_simulation_and_a_csv_log_a_field_measurement(tmp_path):
    from kaplan_fcr_ros.sim.runner import make_request
    request = make_request('fcr-n-step', 0.6, 0.0133)
    assert origin_of(request.metadata()) == 'simulation'
    assert origin_of(dict(request.metadata(), mode='stepped')) == 'simulation'
    assert origin_of(dict(request.metadata(), mode='realtime')) == 'simulation'
    path = write(tmp_path, csv_bytes(*step_log()))
    _t, _signals, meta, _notes = load_csv(path, capacity_mw=D)
    assert origin_of(meta) == 'field measurement'
    # ... and still after `kaplan-fcr import-csv` made a bag of it
    _t, _signals, meta, _notes = load_bag(import_csv(path, tmp_path / 'bag', capacity_mw=D))
    assert origin_of(meta) == 'field measurement'


def test_the_commit_is_this_checkouts_head():
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', 'HEAD'], capture_output=True,
                          text=True, check=True).stdout.strip()
    info = software()
    assert re.fullmatch('[0-9a-f]{40}', info['commit'])
    assert info['commit'] == head
    assert info['name'] == 'kaplan_fcr_ros' and info['dirty'] in (True, False)


def test_provenance_names_and_hashes_every_file_it_read(tmp_path):
    csv = write(tmp_path, csv_bytes(*step_log()))
    programme = ROOT / 'examples' / 'short_programme.yaml'
    unit = UnitConfig.load()
    record = provenance('campaign', unit=unit, inputs=[csv], manifest=programme,
                        edition='2025', settings=EvaluationSettings(t_fme_s=1.0),
                        created='2026-04-01T08:00:00+00:00')
    assert record['created'] == '2026-04-01T08:00:00+00:00'
    assert record['unit']['sha256'] == hashlib.sha256(Path(unit.source).read_bytes()).hexdigest()
    assert record['unit']['characteristic_sha256'] == hashlib.sha256(
        unit.characteristic_path.read_bytes()).hexdigest()
    assert record['manifest']['sha256'] == hashlib.sha256(programme.read_bytes()).hexdigest()
    assert record['inputs'] == [{'path': str(csv), 'kind': 'csv',
                                 'sha256': hashlib.sha256(csv.read_bytes()).hexdigest()}]
    assert record['assumptions'] == {
        'edition': '2025', 't_fme_s': 1.0, 'fme_in_loop': False,
        'performance_extension_decades': 0.0,
        'requirement_9_range': 'between the tested periods'}


def test_the_run_date_is_utc_iso_8601_and_the_fme_in_loop_zeroes_t_fme():
    record = provenance('programme', edition='2023',
                        settings=EvaluationSettings(fme_in_loop=True,
                                                    performance_extension_decades=0.0))
    assert re.fullmatch(r'\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00', record['created'])
    assert record['unit'] is None and record['inputs'] == []
    assert record['assumptions']['t_fme_s'] == 0.0
    assert record['assumptions']['requirement_9_range'] == 'between the tested periods'
    assert requirement_9_range(2) == 'between the tested periods; advice: 2 decades beyond'
