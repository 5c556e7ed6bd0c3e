"""
check-governor's saturation notes (ros/check.saturation) on setpoints made by hand.

The sequence part is the check's ramp: 49.9 to 49.5 Hz in 2 s (200 messages, 10 ms apart).
A linear governor of 2 % droop on the guide vanes answers 0.6 - (f - 50) pu (0.7 pu at
49.9 Hz, 1.1 pu at 49.5 Hz if nothing stopped it).
"""

import numpy as np
import pytest

from kaplan_fcr_ros.ros.check import saturation

F = np.linspace(49.9, 49.5, 200)
LINEAR = 0.6 - (F - 50.0)
RAMP = (0, len(F))


def test_a_linear_governor_never_saturates():
    assert saturation(F, LINEAR * 0.5, RAMP, 0.3) == []


def test_a_slow_governor_keeps_moving_and_is_not_called_saturated():
    # a first-order lag of 30 s behind the linear answer: slow, but never flat on a ramp
    u = np.empty_like(LINEAR)
    u[0] = 0.7
    for k in range(1, len(u)):
        u[k] = u[k - 1] + 0.01 / 30.0 * (LINEAR[k] - u[k - 1])
    assert saturation(F, u, RAMP, 0.6) == []


def test_a_limit_of_its_own_is_named_with_where_it_was_reached():
    (note,) = saturation(F, np.minimum(LINEAR, 0.75), RAMP, 0.6)
    # 0.6 + 0.15 = 0.75 pu at 49.85 Hz: message 25 of the ramp (49.9 - 25 * 0.4 / 199 Hz)
    assert note.startswith('stopped at 0.7500 pu at 49.850 Hz (message 25, +0.1500 pu from '
                           'its 50 Hz level) while the frequency fell on to 49.5 Hz'), note


def test_the_guide_vane_limits_are_named():
    notes = saturation(F, np.minimum(LINEAR, 1.0), RAMP, 0.6)
    # 1.0 pu from 49.6 Hz (message 150 of 200: 0.4 pu of the 0.4 Hz ramp's last 0.1 Hz)
    assert notes[0] == 'at 1 pu (guide vanes fully open) for 0.50 s, first at message 150 ' \
                       '(49.598 Hz)', notes
    assert notes[1].startswith('stopped at 1.0000 pu at 49.598 Hz (message 150'), notes
    closed = saturation(F, np.zeros(len(F)), None)
    assert closed == ['at 0 pu (guide vanes closed) for 2.00 s, first at message 0 '
                      '(49.900 Hz)']


def test_shorter_than_the_window_or_a_nan_is_no_saturation():
    assert saturation(F[:20], np.full(20, 0.7), (0, 20), 0.6) == []  # under 0.3 s
    u = LINEAR.copy()
    u[100:] = np.nan  # NaN is a fault of its own (check-governor names it), not a limit
    assert saturation(F, u, RAMP, 0.6) == []
