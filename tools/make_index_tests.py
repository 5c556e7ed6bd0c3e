"""
Write examples/index_tests.csv: the shipped synthetic characteristic sampled as index tests
would sample a unit (model/synthetic.index_test_points: 300 scattered settings, GV uniform on
[0.3, 1] pu, blade angle within +-0.25 pu of the study cam, power with Gaussian noise of
0.1 MW, seed 7), for `kaplan-fcr characteristic` (docs/unit_file.md).
test_index_characteristic.py draws the same points.
"""

from pathlib import Path

from kaplan_fcr_ros.model.index_tests import write_points
from kaplan_fcr_ros.model.synthetic import index_test_points
from kaplan_fcr_ros.unit_config import UnitConfig

if __name__ == '__main__':
    unit = UnitConfig.load()
    points = index_test_points(unit.get('unit.rated_power_mw'),
                               unit.get('unit.head_m') / unit.get('unit.nominal_head_m'))
    out = Path(__file__).resolve().parent.parent / 'examples' / 'index_tests.csv'
    print(write_points(out, *points,
                       comment='index tests of the study unit (synthetic), head 33.4 m'))
