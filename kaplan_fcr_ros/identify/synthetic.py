"""
Synthetic field logs: a test run through our own model at chosen unit parameters, sampled at
a logger's rate, with power-transducer noise, written as a TSO CSV file. Used by the tests
and by ``bench/identify_demo.py`` to check that ``identify`` recovers known parameters.
"""

from pathlib import Path

import numpy as np

from ..bag.tso_csv import DEFAULT_START, file_name, write_tso_csv
from ..kinds import kind_of
from ..signals.catalog import parse_test
from ..sim.runner import RunRequest, make_request, operating_point_for, simulate
from ..signals.editions import DEFAULT_EDITION


def noisy_power(power_mw, accuracy, rng):
    """Power plus uniform transducer noise of +-``accuracy`` (fraction) of the reading."""
    p = np.asarray(power_mw, dtype=float)
    return p + rng.uniform(-1.0, 1.0, size=p.shape) * accuracy * np.abs(p)


def noisy_position(position_pu, accuracy, rng):
    """Position plus uniform transducer noise of +-``accuracy`` pu (of full travel)."""
    x = np.asarray(position_pu, dtype=float)
    return x + rng.uniform(-1.0, 1.0, size=x.shape) * accuracy


def write_log(out_dir, test, load, droop, unit, fcr_n_droop=None, rate_hz=10.0,
              accuracy=0.005, seed=0, resource='G1', signal=None, test_type=None,
              edition=DEFAULT_EDITION, position_accuracy=0.001):
    """
    Simulate ``test`` on ``unit`` and write it as a TSO CSV in ``out_dir``; returns the path.

    ``signal`` replaces the test's frequency (a :class:`Signal`, e.g. a short custom
    sequence), then ``test`` should be ``replay:...`` and ``test_type`` e.g. ``Normal``.
    Columns: ``InsAcPow`` (noisy, +-``accuracy`` of the reading), ``GridFreq``,
    ``ApplFreqSig``, ``GuideVane`` and ``BladeAng`` (noisy, +-``position_accuracy`` pu of full
    travel; drawn after the power's noise, so the power is the same for any
    ``position_accuracy``), ``ContSetP``.
    """
    if signal is None:
        request = make_request(test, load, droop, fcr_n_droop, unit, edition)
    else:
        spec = parse_test(test)
        request = RunRequest(unit, spec, operating_point_for(spec, load, droop, fcr_n_droop,
                                                             unit), signal, edition)
    result = simulate(request, progress=False)[0]
    step = max(1, int(round(1.0 / (rate_hz * 0.01))))
    idx = slice(None, None, step)
    rng = np.random.default_rng(seed)
    t = result.t[idx]
    f = result['frequency'][idx]
    power = noisy_power(result['power_mw'][idx], accuracy, rng)
    columns = {
        'InsAcPow': power,
        'GridFreq': f, 'ApplFreqSig': f,
        'GuideVane': noisy_position(result['gv_position'][idx], position_accuracy, rng) * 100,
        'BladeAng': noisy_position(result['runner_angle'][idx], position_accuracy, rng) * 100,
        'ContSetP': result['gv_setpoint'][idx] * 100.0,
    }
    spec = request.test
    period = spec.period_s if kind_of(spec).periodic else 0.0
    kind = test_type or {'step': 'Step', 'ramp': 'Ramp', 'replay': 'Normal'}.get(
        spec.kind, f'Sine{period:g}')
    name = file_name(resource, spec.product, kind, DEFAULT_START, float(t[-1]), rate_hz)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # The resolution of `kaplan-fcr export-csv` (and of typical loggers).
    decimals = {'InsAcPow': 2, 'GridFreq': 3, 'ApplFreqSig': 3, 'GuideVane': 3,
                'BladeAng': 3, 'ContSetP': 3}
    return write_tso_csv(out_dir / name, t, columns, DEFAULT_START, period, decimals)


def steps_signal(seconds=80.0):
    """A short FCR-N step sequence for synthetic logs: 50 -> 49.9 -> 50.1 -> 50 Hz at 10, 40
    and 70 % of the log (steps on whole ticks), as a replay signal for :func:`write_log`."""
    from .. import DT
    from ..signals.sequences import Signal
    t = np.arange(int(round(seconds / DT))) * DT
    f = np.full_like(t, 50.0)
    f[t >= 0.1 * seconds - DT / 2] = 49.9
    f[t >= 0.4 * seconds - DT / 2] = 50.1
    f[t >= 0.7 * seconds - DT / 2] = 50.0
    return Signal(t, f, {'kind': 'replay'})
