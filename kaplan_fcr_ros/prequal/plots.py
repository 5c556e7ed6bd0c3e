"""Report figures (matplotlib, Agg): time series with evaluation points, Bode, Nyquist and
disturbance suppression. Every function returns a Figure; the caller saves it.

The per-test figures are made for speed as well (a programme draws one per step and ramp
test): the long series are decimated to the figure's pixel columns, keeping each column's
minimum and maximum (the line drawn is the same at that resolution, extremes included), and
their margins are fixed rather than computed by ``tight_layout`` (which draws every text once
more to measure it).
"""

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import (FixedLocator, FormatStrFormatter, LogLocator,  # noqa: E402
                               NullFormatter, NullLocator)

from ..evaluation.sine import power_system  # noqa: E402
from ..signals.editions import load_edition  # noqa: E402


#: Resolution the figures are saved at (dots per inch).
DPI = 110


def decimate(t, y, columns):
    """
    ``(t, y)`` reduced to at most about ``2 * columns`` samples: per column of samples, its
    minimum and its maximum in time order, plus the first and last sample. A series of at
    most ``4 * columns`` samples is returned as it is.
    """
    t, y = np.asarray(t), np.asarray(y)
    n = len(y)
    if n <= 4 * columns:
        return t, y
    per = int(np.ceil(n / columns))
    rows = int(np.ceil(n / per))
    padded = np.concatenate([y, np.full(rows * per - n, y[-1])]).reshape(rows, per)
    start = np.arange(rows) * per
    idx = np.concatenate([start + np.argmin(padded, axis=1), start + np.argmax(padded, axis=1),
                          [0, n - 1]])
    idx = np.unique(np.minimum(idx, n - 1))
    return t[idx], y[idx]


def _series(ax, t, f, p, title):
    columns = int(ax.figure.get_figwidth() * DPI)
    ax.plot(*decimate(t, p, columns), color='tab:blue', lw=1.0, label='power')
    ax.set_ylabel('power (MW)', color='tab:blue')
    ax.set_xlabel('time (s)')
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(*decimate(t, f, columns), color='tab:red', lw=0.8, alpha=0.7, label='frequency')
    twin.set_ylabel('frequency (Hz)', color='tab:red')
    ax.set_title(title, fontsize=10)
    return twin


def _windows(ax, windows):
    for label, (start, end, level) in windows.items():
        ax.axvspan(start, end, color='tab:green', alpha=0.15)
        ax.hlines(level, start, end, color='tab:green', lw=2)
        ax.annotate(label.replace('P_ss', 'P_ss,'), (end, level), fontsize=7,
                    xytext=(2, 4), textcoords='offset points')


def step_figure(t, f, p, score):
    fig, ax = plt.subplots(figsize=(10, 3.6))
    _series(ax, t, f, p, f'{score.test} at Y0 = {score.operating_point.get("load_gv")}')
    levels = score.info.get('levels', {})
    length = score.info['window_s']  # the steady-state averaging window used in scoring
    windows = {k: (v[1] - length, v[1], levels[k]) for k, v in
               score.info.get('windows', {}).items() if k in levels}
    _windows(ax, windows)
    fig.subplots_adjust(left=0.065, right=0.895, bottom=0.13, top=0.92)
    return fig


def ramp_figure(t, f, p, score):
    info = score.info
    sign = 1.0 if info.get('direction') == 'up' else -1.0
    fig = plt.figure(figsize=(10, 7))
    grid = fig.add_gridspec(2, 2, height_ratios=[1, 1])
    ax = fig.add_subplot(grid[0, :])
    _series(ax, t, f, p, f'{score.test} at Y0 = {score.operating_point.get("load_gv")}, '
                         f'FCR-D droop {score.operating_point.get("fcr_d_droop")}')
    _windows(ax, info.get('windows', {}))
    # Deactivation (Requirement 4).
    deact = load_edition(score.edition)['limits']['fcr_d_deactivation']
    ax4 = fig.add_subplot(grid[1, 0])
    t1, tn = info['t_deactivation'], info['t_nadir']
    m = (t >= t1 - 5) & (t <= tn + 45)
    dp = sign * (p - info['baseline_deactivation'])
    ax4.plot(t[m], dp[m], lw=1.0, label='activated power dP')
    ax4.axhline(info['overshoot_level'], color='gray', ls='--', lw=0.8,
                label=f'min(|dP_nadir|, {deact["nadir_cap_fraction"]:g} dP_theo)')
    ax4.plot([tn], [info['dP_nadir']], 'o', color='tab:orange',
             label=f'nadir (t1 + {deact["nadir_after_s"]:g} s)')
    area = (t >= tn) & (t <= info['t_overshoot_peak'])
    ax4.fill_between(t[area], info['overshoot_level'], dp[area],
                     where=dp[area] > info['overshoot_level'], color='tab:red', alpha=0.3,
                     label=f'E_overshoot = {info["E_overshoot"]:.1f} MWs')
    ax4.set_xlabel('time (s)')
    ax4.set_ylabel('dP (MW)')
    ax4.set_title('Deactivation, Requirement 4', fontsize=9)
    ax4.legend(fontsize=7)
    ax4.grid(alpha=0.3)
    # Activation (Requirements 2, 3), at the edition's time and power fraction.
    act = load_edition(score.edition)['limits']['fcr_d_activation']
    at_s, fraction = act['at_s'], act['power_fraction']
    ax2 = fig.add_subplot(grid[1, 1])
    t0 = info['t_activation']
    m = (t >= t0 - 3) & (t <= t0 + 20)
    dp = sign * (p - info['baseline_activation'])
    ax2.plot(t[m], dp[m], lw=1.0, label='activated power dP')
    fill = (t >= t0) & (t <= t0 + at_s)
    ax2.fill_between(t[fill], 0, dp[fill], alpha=0.2,
                     label=f'E_{at_s:g}s = {info["E_7_5s"]:.1f} MWs')
    ax2.axvline(t0 + at_s, color='tab:orange', ls='--', lw=0.8)
    ax2.plot([t0 + at_s], [info['dP_7_5s']], 'o', color='tab:orange',
             label=f'dP_{at_s:g}s = {info["dP_7_5s"]:.2f} MW')
    ax2.axhline(fraction * score.capacity_mw, color='gray', ls=':', lw=0.8,
                label=f'{fraction:g} dP_theo')
    ax2.set_xlabel('time (s)')
    ax2.set_ylabel('dP (MW)')
    ax2.set_title('Activation, Requirements 2 and 3', fontsize=9)
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    fig.subplots_adjust(left=0.07, right=0.91, bottom=0.07, top=0.96, wspace=0.22,
                        hspace=0.3)
    return fig


def bode_figure(groups):
    """
    Gain and phase of F(jw) per product: tested periods and the interpolation. The tested
    periods are labelled once, on the top axis, with a dotted line through both panels (a
    label beside each point overprints where the products' points lie close together).
    """
    fig, (am, ph) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    tested = set()
    for i, g in enumerate(groups):
        color = f'C{i}'
        periods = np.array([r['period_s'] for r in g.sine])
        gains = np.array([r['gain_normalized'] for r in g.sine])
        phases = np.array([r['phase_deg'] for r in g.sine])
        w = 2 * np.pi / periods
        tested.update(float(p) for p in periods)
        am.loglog(w, gains, 'o', color=color, label=f'{g.product} (tested periods)')
        ph.semilogx(w, phases, 'o', color=color, label=g.product)
        if 'w' in g.info:
            am.loglog(g.info['w'], np.abs(g.info['F']), lw=0.8, color=color,
                      label=f'{g.product} (interpolated)')
            ph.semilogx(g.info['w'], np.degrees(np.unwrap(np.angle(g.info['F']))), lw=0.8,
                        color=color)
    am.set_ylabel('magnitude |F(jw)| (normalised, pu)')
    ph.set_ylabel('phase of F(jw) (deg)')
    ph.set_xlabel('angular frequency w (rad/s)')
    am.set_title('Normalised FCR response F(jw) (Bode)', fontsize=10)
    # Magnitudes often span less than a decade: number every 1-9 step of each decade, or the
    # log axis is left without labels.
    am.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 1.5, 2, 3, 4, 5, 6, 7, 8, 9)))
    am.yaxis.set_major_formatter(FormatStrFormatter('%g'))
    am.yaxis.set_minor_formatter(NullFormatter())
    am.tick_params(axis='y', labelsize=7)
    top = am.secondary_xaxis('top', functions=(lambda w: 2 * np.pi / np.maximum(w, 1e-9),
                                               lambda p: 2 * np.pi / np.maximum(p, 1e-9)))
    top.set_xlabel('tested periods (s)', fontsize=8)
    top.tick_params(labelsize=7)
    low, high = am.get_ylim()
    am.set_ylim(low / 1.15, high * 1.15)
    ph.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
    ph.xaxis.set_major_formatter(FormatStrFormatter('%g'))
    ph.xaxis.set_minor_formatter(NullFormatter())
    top.xaxis.set_major_locator(FixedLocator(sorted(tested)))
    top.xaxis.set_major_formatter(FormatStrFormatter('%g'))
    top.xaxis.set_minor_locator(NullLocator())
    for period in tested:
        for ax in (am, ph):
            ax.axvline(2 * np.pi / period, color='0.6', lw=0.6, ls=':', zorder=0)
    for ax in (am, ph):
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def nyquist_figure(groups, limits):
    fig, ax = plt.subplots(figsize=(6, 6))
    circle = np.linspace(0, 2 * np.pi, 400)
    for radius, style in ((limits['margin'], '-'), (limits['margin_reduced'], '--')):
        ax.plot(-1 + radius * np.cos(circle), radius * np.sin(circle), style, color='tab:red',
                lw=0.9, label=f'|1 + G0| = {radius}')
    for g in groups:
        if 'G0' in g.info:
            g0 = g.info['G0']
            ax.plot(g0.real, g0.imag, lw=1.2,
                    label=f'{g.product}: R = {g.info["stability_margin"]:.3f}')
    ax.plot([-1], [0], 'x', color='k')
    ax.axhline(0, color='gray', lw=0.5)
    ax.axvline(0, color='gray', lw=0.5)
    ax.set_xlim(-2.5, 1.5)
    ax.set_ylim(-2.5, 1.5)
    ax.set_aspect('equal')
    ax.set_xlabel('Re G0(jw)')
    ax.set_ylabel('Im G0(jw)')
    ax.set_title('Nyquist curve of G0 = F G (stability case), Requirement 8', fontsize=10)
    ax.legend(fontsize=7, loc='lower right')
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def disturbance_figure(groups, perf_limits):
    fig, ax = plt.subplots(figsize=(7, 4))
    drawn = False
    for g in groups:
        if 'performance' not in g.info:
            continue
        w = g.info.get('w_performance', g.info['w'])  # Requirement 9's (extended) grid
        curves = g.info['performance']
        if not drawn:
            ax.loglog(w, curves['inv_d'], 'k--', lw=1, label=f'|1/D(jw)|, D = 1/('
                      f'{perf_limits["disturbance_time_constant_s"]:g} s + 1)')
            drawn = True
        ax.loglog(w, perf_limits['factor'] * curves['abs_gc'], lw=1.2,
                  label=f'{g.product}: {perf_limits["factor"]:g} |G/(1 + F G)|')
    ax.set_xlabel('angular frequency w (rad/s)')
    ax.set_ylabel('magnitude (pu)')
    ax.set_title('Disturbance suppression (performance case), Requirement 9', fontsize=10)
    ax.grid(alpha=0.3, which='both')
    if drawn:
        ax.legend(fontsize=7)
    ax.xaxis.set_minor_formatter(NullFormatter())
    fig.tight_layout()
    return fig


def warm():
    """Draw a small figure and throw it away: the fonts and text caches a first figure fills
    (about 0.5 s) are then filled in this process, and in the processes it forks."""
    import io
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1], label='x')
    ax.set_title('warm', fontsize=10)
    ax.set_xlabel('time (s)')
    ax.legend(fontsize=7)
    fig.savefig(io.BytesIO(), dpi=DPI)
    plt.close(fig)


def save(fig, path):
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


__all__ = ['step_figure', 'ramp_figure', 'bode_figure', 'nyquist_figure',
           'disturbance_figure', 'save', 'power_system']
