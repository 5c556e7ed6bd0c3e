"""
`kaplan-fcr characteristic` (issue 18, item 4): the shipped synthetic characteristic, sampled
at 300 scattered index-test points with noise, is rebuilt close to itself, and a unit on the
rebuilt characteristic gives the same capacities.

Expected values come from the synthetic characteristic itself (model/synthetic.py) and from
the study unit's capacities on it (UnitModel.capacity_mw, the dP_theo every scored test and
prequal use). The points: GV uniform on [0.3, 1] pu, blade angle within +-0.25 pu of the
study cam (index tests are run around the combination curve), power with Gaussian noise of
0.1 MW (0.2 % of the rated 48 MW), seed 7.
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.model.index_tests import (IndexPoints, SparseDataError, build, read_points,
                                              write_points)
from kaplan_fcr_ros.model.synthetic import index_test_points
from kaplan_fcr_ros.model.unit import UnitModel
from kaplan_fcr_ros.prequal.programme import build_requests, load_programme
from kaplan_fcr_ros.sim.spec import tested_capacity_mw as capacity_of
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT, UnitConfig

BASE = UnitConfig.load()
NOISE_MW = 0.1


def index_points(n=300, seed=7):
    return index_test_points(BASE.get('unit.rated_power_mw'),
                             BASE.get('unit.head_m') / BASE.get('unit.nominal_head_m'),
                             n=n, seed=seed, noise_mw=NOISE_MW)


def write_csv(path, gv, blade, power):
    return write_points(path, gv, blade, power, comment='index tests at 33.4 m')


@pytest.fixture(scope='module')
def rebuilt(tmp_path_factory):
    folder = tmp_path_factory.mktemp('char')
    csv = write_csv(folder / 'index.csv', *index_points())
    out = folder / 'out'
    assert main(['characteristic', str(csv), '--out', str(out)]) == 0
    return csv, out


def test_the_rebuilt_characteristic_is_the_synthetic_one(rebuilt):
    _csv, out = rebuilt
    for name in ('characteristic.npz', 'characteristic.png', 'characteristic.json',
                 'unit.yaml'):
        assert (out / name).exists(), name
    summary = json.loads((out / 'characteristic.json').read_text())
    # the fit averages the noise: its cross-validated error is within 20 % of the noise
    assert summary['cv_rms_mw'] == pytest.approx(NOISE_MW, rel=0.2)
    original = UnitModel(BASE)
    unit = UnitConfig.load(out / 'unit.yaml')
    model = UnitModel(unit)
    gv = np.linspace(0.4, 0.95, 56)
    # along the cam the rebuilt power is within 0.1 MW (0.2 % of rated) of the original
    assert np.max(np.abs(model.cam_power_mw(gv) - original.cam_power_mw(gv))) < 0.1
    # and the model's own combination curve within 0.02 pu of the blade travel
    assert np.max(np.abs(np.polyval(model.combination, gv)
                         - np.polyval(original.combination, gv))) < 0.02


def test_capacities_of_the_study_programme_within_2_percent(rebuilt):
    _csv, out = rebuilt
    original = UnitModel(BASE)
    model = UnitModel(UnitConfig.load(out / 'unit.yaml'))
    _name, entries = load_programme(PACKAGE_ROOT / 'config' / 'programmes' / 'study.yaml')
    checked = 0
    for _entry, request in build_requests(entries, BASE, '2025'):
        test, op = request.test, request.op
        a, b = capacity_of(original, test, op), capacity_of(model, test, op)
        assert b == pytest.approx(a, rel=0.02), (test.name, op)
        checked += 1
    assert checked == 32


def test_prequal_on_the_rebuilt_unit_gives_the_same_capacities(rebuilt, tmp_path):
    # Two of the study's tests (the FCR-N step at 1.33 % and the FCR-D up ramp at 8 % beside
    # FCR-N, the point the rebuild fits least well); each point's capacity is k_red dP_theo.
    _csv, out = rebuilt
    programme = tmp_path / 'p.yaml'
    programme.write_text('name: two\ntests:\n'
                         '  - {id: 1, test: fcr-n-step, initial_gv: 0.60, droop: 0.0133}\n'
                         '  - {id: 30, test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.08, '
                         'fcr_n_droop: 0.04}\n')
    capacities = []
    for unit, name in ((None, 'original'), (out / 'unit.yaml', 'rebuilt')):
        args = ['prequal', '--programme', str(programme), '--out', str(tmp_path / name),
                '--workers', '1']
        if unit:
            args += ['--unit', str(unit)]
        assert main(args) in (0, 1)
        summary = json.loads((tmp_path / name / 'results.json').read_text())['summary']
        capacities.append({(product, p['test']): p['capacity_mw']
                           for product, entry in summary.items() for p in entry['points']})
    original, rebuilt_caps = capacities
    assert set(original) == set(rebuilt_caps) and len(original) == 2
    for key, value in original.items():
        assert rebuilt_caps[key] == pytest.approx(value, rel=0.02), key


def test_a_sparse_region_is_named():
    gv, blade, power = index_points()
    keep = (gv < 0.55) | (gv > 0.72)  # no index test between 55 and 72 % GV
    with pytest.raises(SparseDataError, match=r'GV 0\.5[5-9]-0\.(69|7[0-2]) pu'):
        build(IndexPoints(gv[keep], blade[keep], power[keep], source='gap.csv'),
              BASE.get('unit.rated_power_mw'), BASE.get('unit.head_m'))


def test_bad_index_files_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('gv_pct,power_mw\n50,20\n')
    assert main(['characteristic', str(bad), '--out', str(tmp_path / 'o')]) == 2
    assert 'blade angle' in capsys.readouterr().err
    bad.write_text('gv_pct,blade_pct,power_mw\n50,40,x\n')
    with pytest.raises(ValueError, match=r'bad.csv, line 2, column power_mw'):
        read_points(bad)
    bad.write_text('gv_pct,blade_pct,power_mw\n150,40,20\n')
    with pytest.raises(ValueError, match=r'line 2, column gv_pct: 1.5 pu'):
        read_points(bad)
