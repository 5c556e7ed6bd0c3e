"""
Identify unit parameters from recorded tests (bags or TSO CSVs): simulate each log's
frequency through the model and fit the parameters to the measured power.

Pure core: no rclpy. ``identify(paths, ...)`` is what ``kaplan-fcr identify`` runs.
"""

from pathlib import Path

from ..errors import InputError
from ..kinds import names_a_set
from ..unit_config import UnitConfig
from .fit import DEFAULT_KEYS, Problem, fit, parameters
from .logs import expand_logs, load_log
from .report import write_outputs
from ..signals.editions import DEFAULT_EDITION

__all__ = ['DEFAULT_KEYS', 'collect_logs', 'identify', 'identify_report', 'load_log']


def collect_logs(paths, unit, droop=None, fcr_n_droop=None, load=None, test=None,
                 edition=None, manifest=None, positions=True):
    """
    ``(files, logs)``: the :class:`~.logs.FitLog` of every path (folders expanded; ``droop``
    one value for all paths or one per path) and of every entry of a campaign ``manifest``
    (its ``file``, ``test``, ``period``, ``initial_gv`` as the load setpoint, ``droop`` and
    ``fcr_n_droop``; a key it leaves out falls back to the options).
    """
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths or [])
    droops = list(droop) if isinstance(droop, (list, tuple)) else [droop] * len(paths)
    if len(droops) == 1:
        droops = droops * len(paths)
    if len(droops) != len(paths):
        raise InputError(f'--droop: given {len(droops)} times for {len(paths)} paths; expected '
                         'once for all or once per path, in order')
    options = {'fcr_n_droop': fcr_n_droop, 'load': load, 'test': test, 'edition': edition,
               'positions': positions}
    files, logs = [], []
    for path, ep in zip(paths, droops):
        for file in expand_logs([path]):
            files.append(file)
            logs.append(load_log(file, unit, droop=ep, **options))
    if manifest:
        from ..prequal.campaign import load_manifest
        _name, entries = load_manifest(manifest)
        for e in entries:
            name = e.test or test
            if name and e.period and names_a_set(name):
                name = f'{name}:{e.period:g}'
            try:
                log = load_log(e.file, unit, droop=e.droop if e.droop is not None else (
                    droops[0] if len(set(droops)) == 1 and droops else None),
                    fcr_n_droop=e.fcr_n_droop if e.fcr_n_droop is not None else fcr_n_droop,
                    load=e.initial_gv if e.initial_gv is not None else load, test=name,
                    edition=edition, positions=positions)
            except InputError as exc:
                raise InputError(f'{e.where}: {exc}') from None
            if e.initial_gv is not None:
                log.op_source = f'{e.where}, initial_gv'
            files.append(Path(e.file))
            logs.append(log)
    if not logs:
        raise InputError('identify: expected at least one bag or TSO CSV (PATH or --manifest)')
    if len({str(Path(f).resolve()) for f in files}) != len(files):
        raise InputError('identify: a log is named twice')
    return files, logs


def identify(paths, unit=None, keys=None, out='identify', droop=None, fcr_n_droop=None,
             load=None, test=None, edition=None, offset=True, max_nfev=30,
             global_samples=16, manifest=None, positions=True, profile_points=10):
    """
    Fit ``keys`` (dotted unit keys, default ``DEFAULT_KEYS``) of ``unit`` (a UnitConfig; the
    study unit by default) to the logs named by ``paths`` (and a campaign ``manifest``) and
    write the results in ``out``. ``droop`` (for CSVs) is one value for all paths or a list
    with one per path. See :func:`collect_logs`. ``positions=False`` fits the power only
    (the logs' GV and blade columns left out); ``profile_points`` per parameter give the
    profile intervals (0: Jacobian intervals only).

    Returns ``(result, (unit_path, json_path, html_path))``; ``result`` holds
    ``parameters`` (per key ``value``, ``ci``, ``determined``...), ``tests`` (fit error per
    log) and the optimiser's record.
    """
    unit = unit or UnitConfig.load()
    files, logs = collect_logs(paths, unit, droop, fcr_n_droop, load, test, edition, manifest,
                               positions)
    problem = Problem(logs, unit, parameters(unit, keys), offset=offset)
    result = fit(problem, max_nfev=max_nfev, global_samples=global_samples,
                 profile_points=profile_points)
    record = {'droop': droop, 'fcr_n_droop': fcr_n_droop, 'load': load, 'test': test,
              'edition': edition, 'manifest': str(manifest) if manifest else None,
              'keys': [p.key for p in problem.params], 'offset': offset,
              'max_nfev': max_nfev, 'global_samples': global_samples,
              'positions': positions, 'profile_points': profile_points,
              'logs': [str(p) for p in files]}
    paths_out = write_outputs(out, unit, logs, result, record)
    return result, paths_out


def identify_report(report, unit=None, keys=None, out='identify', edition=None, max_nfev=30,
                    global_samples=16, profile_points=10):
    """
    Fit ``keys`` of ``unit`` to a test report (``identify --report``; :mod:`.report_fit`):
    the report's tests simulated and scored, their quantities fitted to the measured ones.
    Writes the unit file, ``identify.json`` and ``identify.html`` in ``out``; when the report
    is a results JSON with verdicts, the fitted unit's predicted verdicts are compared with
    them (``comparison``). Returns ``(result, (unit_path, json_path, html_path))``.
    """
    from .compare import compare
    from .report import write_report_outputs
    from .report_fit import ReportProblem, fit_report, load_report
    unit = unit or UnitConfig.load()
    entries, targets = load_report(report)
    problem = ReportProblem(unit, parameters(unit, keys), entries, targets,
                            str(edition or DEFAULT_EDITION))
    result = fit_report(problem, max_nfev=max_nfev, global_samples=global_samples,
                        profile_points=profile_points)
    if Path(report).suffix.lower() == '.json':
        from .compare import load_measured
        measured = load_measured(report)
        result['comparison'] = compare(result['predicted_tests'], measured)
    record = {'report': str(report), 'edition': edition,
              'keys': [p.key for p in problem.params], 'max_nfev': max_nfev,
              'global_samples': global_samples, 'profile_points': profile_points,
              'tests': [e['test'] for e in entries.values()]}
    return result, write_report_outputs(out, unit, result, record)
