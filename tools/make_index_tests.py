"""
Write examples/index_tests.csv: the shipped synthetic characteristic sampled as index tests
would sample a unit (300 scattered settings, GV uniform on [0.3, 1] pu, blade angle within
+-0.25 pu of the study cam, power with Gaussian noise of 0.1 MW, seed 7), for
`kaplan-fcr characteristic` (docs/unit_file.md). test_index_characteristic.py draws the same
points.
"""

from pathlib import Path

import numpy as np

from kaplan_fcr_ros.model.synthetic import STUDY_CAM, synthetic_kaplan
from kaplan_fcr_ros.unit_config import UnitConfig


def index_points(n=300, seed=7, noise_mw=0.1):
    """``(gv, blade, power_mw)`` of ``n`` noisy index-test points on the study unit."""
    unit = UnitConfig.load()
    rng = np.random.default_rng(seed)
    gv = rng.uniform(0.3, 1.0, n)
    blade = np.clip(np.clip(np.polyval(STUDY_CAM, gv), 0, 1) + rng.uniform(-0.25, 0.25, n),
                    0, 1)
    head_ratio = unit.get('unit.head_m') / unit.get('unit.nominal_head_m')
    power = synthetic_kaplan().power(gv, blade, head_ratio) * unit.get('unit.rated_power_mw')
    return gv, blade, power + rng.normal(0, noise_mw, n)


def write_csv(path, gv, blade, power):
    """The points as a CSV with the header ``gv_pct,blade_pct,power_mw``."""
    rows = '\n'.join(f'{g * 100:.3f},{b * 100:.3f},{p:.3f}' for g, b, p in zip(gv, blade, power))
    Path(path).write_text('# index tests of the study unit (synthetic), head 33.4 m\n'
                          'gv_pct,blade_pct,power_mw\n' + rows + '\n')
    return path


if __name__ == '__main__':
    out = Path(__file__).resolve().parent.parent / 'examples' / 'index_tests.csv'
    print(write_csv(out, *index_points()))
