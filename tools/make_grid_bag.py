"""Write bags/grid_frequency_1h: one hour of synthetic Nordic grid frequency at 10 Hz."""

import json
import shutil
from pathlib import Path

import numpy as np

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.bag.writer import BagWriter
from kaplan_fcr_ros.signals.synthetic_grid import grid_frequency
from kaplan_fcr_ros.topics import FREQUENCY, RUN_METADATA, absolute, qos_profile

if __name__ == '__main__':
    out = Path(__file__).resolve().parent.parent / 'bags' / 'grid_frequency_1h'
    shutil.rmtree(out, ignore_errors=True)
    t, f = grid_frequency()
    meta = {'kind': 'grid-frequency', 'source': 'synthetic',
            'generator': 'kaplan_fcr_ros.signals.synthetic_grid.grid_frequency (seed 2024)',
            'rate_hz': 10.0, 'duration_s': 3600.0,
            'std_hz': float(np.std(f)),
            'share_within_49_9_50_1': float(np.mean(np.abs(f - 50) <= 0.1))}
    with BagWriter(out) as bag:
        name = absolute(RUN_METADATA.name)
        bag.add_topic(name, RUN_METADATA.msgtype, qos_profile(RUN_METADATA))
        bag.write(name, 0, cdr.encode_string(json.dumps(meta)))
        name = absolute(FREQUENCY.name)
        bag.add_topic(name, FREQUENCY.msgtype, qos_profile(FREQUENCY))
        for k, row in enumerate(cdr.float64_batch(f)):
            bag.write(name, int(round(t[k] * 1e9)), row.tobytes())
    print(out, json.dumps(meta))
