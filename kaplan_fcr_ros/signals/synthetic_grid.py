"""
Synthetic Nordic grid frequency for normal-operation replay (bags/grid_frequency_1h).

A sum of three seeded random processes, with statistics chosen to resemble the Nordic
synchronous area in normal operation (not a recording):

* a slow Ornstein-Uhlenbeck component (time constant ``slow_tau_s``, 300 s), the load and
  generation imbalance between hourly schedule steps;
* the inter-area electromechanical mode, white noise through a resonant second-order filter
  at ``mode_period_s`` (60 s, within the observed 40-90 s band) with damping ``mode_damping``;
* measurement-level noise (``noise_hz``, 2 mHz).

Scaled so that the standard deviation of the sum is ``std_hz`` (0.04 Hz): the frequency
stays within the 49.9-50.1 Hz band about 98 % of the time, as Nordic statistics show.
"""

import numpy as np


def grid_frequency(duration_s=3600.0, rate_hz=10.0, seed=2024, std_hz=0.04, slow_tau_s=300.0,
                   mode_period_s=60.0, mode_damping=0.15, mode_share=0.45, noise_hz=0.002):
    """Return ``(t, f)``: time (s) from 0 and frequency (Hz) at ``rate_hz``."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    a = np.exp(-dt / slow_tau_s)
    slow = np.empty(n)
    slow[0] = 0.0
    w = rng.standard_normal(n) * np.sqrt(1 - a * a)
    for k in range(1, n):
        slow[k] = a * slow[k - 1] + w[k]
    # Resonant mode: x'' + 2 z w0 x' + w0^2 x = noise, semi-implicit Euler at dt.
    w0 = 2 * np.pi / mode_period_s
    x, v = 0.0, 0.0
    mode = np.empty(n)
    drive = rng.standard_normal(n)
    for k in range(n):
        v += dt * (-2 * mode_damping * w0 * v - w0 * w0 * x + drive[k] / np.sqrt(dt))
        x += dt * v
        mode[k] = x
    slow /= slow.std()
    mode /= mode.std()
    mix = np.sqrt(1 - mode_share) * slow + np.sqrt(mode_share) * mode
    f = 50.0 + std_hz * mix / mix.std() + noise_hz * rng.standard_normal(n)
    return np.arange(n) * dt, f
