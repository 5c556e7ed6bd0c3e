"""
Identify unit parameters from recorded tests (bags or TSO CSVs): simulate each log's
frequency through the model and fit the parameters to the measured power.

Pure core: no rclpy. ``identify(paths, ...)`` is what ``kaplan-fcr identify`` runs.
"""

from pathlib import Path

from ..errors import InputError
from ..unit_config import UnitConfig
from .fit import DEFAULT_KEYS, Problem, fit, parameters
from .logs import expand_logs, load_log
from .report import write_outputs

__all__ = ['DEFAULT_KEYS', 'identify', 'load_log']


def identify(paths, unit=None, keys=None, out='identify', droop=None, fcr_n_droop=None,
             load=None, test=None, edition=None, offset=True, max_nfev=30,
             global_samples=16):
    """
    Fit ``keys`` (dotted unit keys, default ``DEFAULT_KEYS``) of ``unit`` (a UnitConfig; the
    study unit by default) to the logs named by ``paths`` and write the results in ``out``.
    ``droop`` (for CSVs) is one value for all paths or a list with one per path.

    Returns ``(result, (unit_path, json_path, html_path))``; ``result`` holds
    ``parameters`` (per key ``value``, ``ci``, ``determined``...), ``tests`` (fit error per
    log) and the optimiser's record.
    """
    unit = unit or UnitConfig.load()
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    droops = list(droop) if isinstance(droop, (list, tuple)) else [droop] * len(paths)
    if len(droops) == 1:
        droops = droops * len(paths)
    if len(droops) != len(paths):
        raise InputError(f'--droop: given {len(droops)} times for {len(paths)} paths; expected '
                         'once for all or once per path, in order')
    options = {'fcr_n_droop': fcr_n_droop, 'load': load, 'test': test, 'edition': edition}
    files, logs = [], []
    for path, ep in zip(paths, droops):
        for file in expand_logs([path]):
            files.append(file)
            logs.append(load_log(file, unit, droop=ep, **options))
    if not logs:
        raise InputError('identify: expected at least one bag or TSO CSV')
    models = {str(Path(log.path)) for log in logs}
    if len(models) != len(logs):
        raise InputError('identify: a log is named twice')
    problem = Problem(logs, unit, parameters(unit, keys), offset=offset)
    result = fit(problem, max_nfev=max_nfev, global_samples=global_samples)
    record = dict(options, droop=droops, keys=[p.key for p in problem.params], offset=offset,
                  max_nfev=max_nfev, global_samples=global_samples,
                  logs=[str(p) for p in files])
    paths_out = write_outputs(out, unit, logs, result, record)
    return result, paths_out
