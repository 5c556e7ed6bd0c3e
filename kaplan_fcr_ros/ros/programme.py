"""
``prequal`` against the governor under test: every run of a programme on the node graph, one
after another, against the same governor (an external node, a PLC through the bridge, or the
built-in one), then one results document and report of the in-process programme's shape.

Each run is one :func:`~kaplan_fcr_ros.ros.launcher.launch` of its programme entry (the
entry's operating point is handed to the governor by that launch: ``run/operating_point`` for
a node, the set-up registers for a PLC), its bag in ``OUT/bags/<id>_<test>`` as the
in-process programme names them, its live result in the bag. The folder's ``graph_run.json``
says what the runs are of (programme, unit, edition, tests, the cut, the governor and the
graph's options) so that ``resume`` continues only the same programme against the same
governor: a bag already complete (its run done, its final result in it) is kept, an
incomplete one is moved to ``OUT/incomplete/`` (never deleted) and run again. The document is
scored from the bags by the results core (what ``score`` of the bags gives), with the
programme's own test ids, and names the device under test.
"""

import json
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from .. import DT
from ..core.recording import Recording
from ..errors import InputError
from ..kinds import kind_of
from ..output_files import write_atomic
from ..progress import format_duration
from .launch_progress import Progress

#: Start-up of one launch beyond its ticks (s: the namespace claim, the nodes' start, a
#: foreign governor's settle), for the estimate up front; the progress lines then measure.
STARTUP_S = {'single': 5.0, 'multi': 10.0}
#: The folder's record of what its runs are of.
RUN_FILE = 'graph_run.json'


class ProgrammeAborted(Exception):
    """A run could not start at all (the graph refused it): the runs after it would fail
    alike. The message names the run and why; complete runs are kept for ``resume``."""


def select_tests(entries, tests, where='--tests'):
    """The programme's entries named in ``tests`` (their ids, comma-separated, as the
    programme writes them: ``1,5-14,25``), in the programme's order; all for None."""
    if tests is None:
        return entries
    wanted = [t.strip() for t in str(tests).split(',') if t.strip()]
    ids = [str(e['id']) for e in entries]
    unknown = [t for t in wanted if t not in ids]
    if not wanted or unknown:
        what = (f'no test {", ".join(unknown)} in the programme' if unknown else 'no id')
        raise InputError(f'{where} {tests!r}: {what}; expected its ids ({", ".join(ids)}), '
                         'comma-separated')
    return [e for e in entries if str(e['id']) in wanted]


def _plc_of(opts):
    """A PLC run's device: address, port and map (with its SHA-256); None for a node."""
    if opts.governor != 'modbus':
        return None
    from ..provenance import sha256_input
    return {'host': opts.plc_host, 'port': opts.plc_port,
            'map': str(Path(opts.plc_map).resolve()), 'map_sha256': sha256_input(opts.plc_map)}


def run_record(programme_path, unit, edition, tests, stop_s, opts, settle_s=0.0):
    """What a folder's runs are of (``graph_run.json``): compared key by key on resume
    (``settle_s``: a folder of before the settle phase has none, and equals 0)."""
    from ..provenance import sha256_input
    return {'schema': 1, 'programme': str(Path(programme_path).resolve()),
            'programme_sha256': sha256_input(programme_path),
            'unit': unit.to_dict(), 'edition': str(edition), 'tests': tests,
            'stop_s': stop_s, 'settle_s': float(settle_s or 0.0), 'governor': opts.governor,
            'mode': opts.mode, 'layout': opts.layout, 'namespace': opts.namespace,
            'plc': _plc_of(opts)}


def _check_resume(out, record):
    path = Path(out) / RUN_FILE
    try:
        before = json.loads(path.read_text())
    except (OSError, ValueError):
        raise InputError(f'--resume: {path} missing or unreadable: {out} holds no graph '
                         'programme to continue (start one without --resume)') from None
    before.setdefault('settle_s', 0.0)  # a folder of before the settle phase
    differ = [k for k in record if before.get(k) != record[k]]
    if differ:
        raise InputError(f'--resume: {out} holds runs of another programme or governor '
                         f'({", ".join(differ)} differ from this command\'s); run the same '
                         'command with --resume, or choose a new --out')


def bag_complete(bag):
    """Whether ``bag`` holds a run that finished with its final result (resume keeps it)."""
    from .launcher import _finish
    if not Path(bag).is_dir():
        return False
    return _finish(bag, 0, '', 0.0).complete


def _move_aside(bag, out):
    """An incomplete bag of an interrupted run, kept under ``OUT/incomplete/``."""
    from ..paths import unique_dir
    target = unique_dir(Path(out) / 'incomplete', Path(bag).name)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(bag), str(target))
    logs = Path(str(bag) + '_logs')
    if logs.exists():
        shutil.move(str(logs), str(target) + '_logs')
    return target


def started_ticking(result):
    """Whether a launch got as far as its first tick (else the graph never came together:
    a governor that is not there, a namespace in use; the runs after it would fail alike)."""
    if not Path(result.bag).exists():
        return False
    status = result.status if isinstance(result.status, dict) else {}
    return bool(result.complete or status.get('ticks') or status.get('sent')
                or (result.metadata or {}).get('governor'))


def _verdict(result):
    """One word for a run's live result."""
    if not result.complete:
        first = (result.message or 'incomplete').strip().splitlines()
        return f'failed: {first[0] if first else "incomplete"}'
    live = result.results or {}
    if not live.get('evaluable', True):
        return 'not evaluable'
    return {True: 'pass', False: 'FAIL', None: 'scored'}[live.get('passed')]


#: The settle phase of each test of ``prequal --governor`` (s; evaluation/settle.py).
DEFAULT_SETTLE_S = 20.0


def run_on_graph(programme=None, unit=None, edition=None, out='prequal', settings=None,
                 opts=None, tests=None, stop_s=None, resume=False, t_fme_s=1.0,
                 progress=True, report=True, settle_s=0.0):
    """
    Run programme ``programme`` (a path; default the study's) on the graph, each run with
    the launch options ``opts`` (:class:`~kaplan_fcr_ros.ros.launcher.LaunchOptions`: the
    governor, mode, layout, namespace, domain, PLC...), score the bags and write
    ``out/results.json`` and the report. ``tests``: ids to run (``'1,5-14'``); ``stop_s``:
    cut every signal after that many seconds (a dry run); ``settle_s``: a settle phase of
    that many seconds before each test signal (``prequal --governor``: ``DEFAULT_SETTLE_S``);
    ``resume``: continue the runs of the same command in ``out``.

    Returns ``(document, runs, sine_groups)`` as
    :func:`~kaplan_fcr_ros.prequal.programme.run_programme` does. Raises KeyboardInterrupt
    (the complete runs kept for ``resume``) and :class:`ProgrammeAborted`.
    """
    from ..prequal.programme import (DEFAULT_PROGRAMME, bag_dir_name, build_requests,
                                     load_programme)
    from ..signals.editions import DEFAULT_EDITION
    from ..unit_config import UnitConfig
    from .launcher import LaunchOptions
    started = time.monotonic()
    edition = str(edition or DEFAULT_EDITION)
    unit = unit or UnitConfig.load()
    opts = opts or LaunchOptions()
    programme_path = Path(programme or DEFAULT_PROGRAMME)
    name, entries = load_programme(programme_path)
    entries = select_tests(entries, tests)
    pairs = build_requests(entries, unit, edition, stop_s=stop_s, settle_s=settle_s)
    out = Path(out)
    bags = out / 'bags'
    if opts.governor == 'modbus':  # the map and the PLC options refused before any run
        from .modbus_bridge import BridgeLaunch
        BridgeLaunch(opts.plc_map, opts.plc_host, opts.plc_port, opts.plc_timeout_s, opts.mode)
    record = run_record(programme_path, unit, edition, tests, stop_s, opts, settle_s)
    if resume:
        _check_resume(out, record)
    elif bags.exists() and any(bags.iterdir()):
        raise InputError(f'--out {out}: already holds bags; --resume continues the runs of '
                         'the same command there, or choose a new directory')
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / RUN_FILE, json.dumps(record, indent=1))
    shown = Progress(None, opts.mode, opts.layout, progress, test=name, ticks=0)
    paths, pending = [], []
    for entry, request in pairs:
        bag = bags / bag_dir_name(entry, request)
        paths.append(bag)
        if bag.exists() and bag_complete(bag):
            continue
        if bag.exists():
            shown.say(f'{bag.name}: incomplete, moved to {_move_aside(bag, out)}; run again')
        pending.append((entry, request, bag))

    def expected(request):
        return Progress(request, opts.mode, opts.layout, False).expected_wall_s() + \
            STARTUP_S[opts.layout]
    left = sum(expected(r) for _e, r, _b in pending)
    settle_ticks = int(round((settle_s or 0.0) / DT))
    signal_s = sum(len(r.signal.f) - settle_ticks for _e, r in pairs) * DT
    shown.say(f'prequal {name} on the graph ({opts.governor} governor, {opts.mode} '
              f'{opts.layout}): {len(pairs)} runs, {format_duration(signal_s)} of test signal'
              + (f', each after a {settle_s:g} s settle phase' if settle_ticks else '')
              + (f', {len(pairs) - len(pending)} complete already (kept)' if
                 len(pending) < len(pairs) else '')
              + f'; expected wall time about {format_duration(left)}')
    with tempfile.TemporaryDirectory(prefix='kfr_programme_') as jobs:  # each launch's files
        graph_s = _run_pending(pending, opts, out, bags, t_fme_s, shown, started, left,
                               expected, Path(jobs))
    return _document_of_bags(name, programme_path, unit, edition, settings, pairs, paths,
                             opts, out, started, graph_s, report)


def _run_pending(pending, opts, out, bags, t_fme_s, shown, started, left, expected, jobs):
    """Launch the runs still to do, one after another; returns their wall time."""
    graph_s = 0.0
    for i, (entry, request, bag) in enumerate(pending):
        run_started = time.monotonic()
        shown.say(f'[{i + 1}/{len(pending)}] {bag.name}: {request.test.name} at Y0 '
                  f'{request.op.load_gv:g}, {format_duration(time.monotonic() - started)} '
                  f'elapsed, ETA {format_duration(left)}')
        result = launch_in_child(request, replace(opts, out=bags, bag_name=bag.name,
                                                  progress=False, t_fme_s=t_fme_s),
                                 jobs / f'{bag.name}.json')
        wall = time.monotonic() - run_started
        graph_s += wall
        left = max(0.0, left - expected(request))
        if result.returncode == 130:
            shown.say(f'{bag.name}: interrupted; {i} of {len(pending)} runs of this call '
                      f'complete in {out / "bags"} (continue with --resume)')
            raise KeyboardInterrupt
        if not started_ticking(result):
            raise ProgrammeAborted(f'{bag.name}: the run could not start: '
                                   f'{(result.message or "").strip() or "no bag"}; '
                                   f'{i} run(s) of {len(pending)} done in {bags} (continue '
                                   'with --resume once the cause is fixed)')
        shown.say(f'[{i + 1}/{len(pending)}] {bag.name}: {_verdict(result)}, '
                  f'{format_duration(wall)}')
    return graph_s


def launch_in_child(request, opts, job_file):
    """
    One :func:`~kaplan_fcr_ros.ros.launcher.launch` in a process of its own (this module's
    ``main``), waited for; returns its :class:`~kaplan_fcr_ros.ros.launcher.LaunchResult`.

    A process of its own per run: the DDS participants of a launch stay on the graph as long
    as the process that made them lives (seen: 30 s and more after rclpy's shutdown of their
    context), and the next run's namespace claim would find them and refuse it; they leave
    with their process. The child ends with this process (SIGTERM at its death, also on
    SIGKILL); a Ctrl-C reaches both, the child finalizes its bag and this one waits for it.
    """
    import os
    import signal
    import subprocess
    import sys
    from dataclasses import asdict

    from ..sim.spec import RunSpec
    from .launcher import LaunchResult
    spec = request if isinstance(request, RunSpec) else RunSpec.from_request(request,
                                                                             mode=opts.mode)
    job_file = Path(job_file)
    job_file.parent.mkdir(parents=True, exist_ok=True)
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()}
    result_file = job_file.with_suffix('.result.json')
    result_file.unlink(missing_ok=True)
    write_atomic(job_file, json.dumps({'spec': spec.to_dict(), 'options': options,
                                       'result': str(result_file)}))
    package_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [package_root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    proc = subprocess.Popen([sys.executable, '-P', '-m', 'kaplan_fcr_ros.ros.programme',
                             str(job_file)], env=env)
    interrupted = False
    while True:
        try:
            proc.wait()
            break
        except KeyboardInterrupt:  # a Ctrl-C reaches the child too; a signal sent to this
            interrupted = True     # process alone is passed on: the child finishes its bag
            try:
                proc.send_signal(signal.SIGINT)
            except OSError:
                pass
    try:
        data = json.loads(result_file.read_text())
    except (OSError, ValueError):
        data = {'bag': str(Path(opts.out) / opts.bag_name), 'returncode': 130 if interrupted
                else (proc.returncode or 1),
                'message': f'the run\'s process ended with exit status {proc.returncode} '
                           'and no result'}
    result = LaunchResult(Path(data['bag']), int(data['returncode']), data.get('message', ''),
                          results=data.get('results'), status=data.get('status'),
                          wall_s=float(data.get('wall_s') or 0.0),
                          metadata=data.get('metadata') or {},
                          complete=bool(data.get('complete')), run_id=data.get('run_id', ''))
    if interrupted and result.returncode != 130:
        result.returncode = 130
    return result


def main(argv=None):
    """A launch of :func:`launch_in_child`: ``python -m kaplan_fcr_ros.ros.programme JOB``."""
    import signal
    import sys

    from ..procs import die_with_parent
    from ..sim.spec import RunSpec
    from .launcher import LaunchOptions, _launch
    die_with_parent(signal.SIGTERM)
    job_file = Path((argv or sys.argv[1:])[0])
    job = json.loads(job_file.read_text())
    spec = RunSpec.from_json(json.dumps(job['spec']), str(job_file))
    try:
        result = _launch(spec, LaunchOptions(**job['options']))
    except KeyboardInterrupt:  # before the launcher took the signals over: nothing started
        result = None
        data = {'bag': str(Path(job['options']['out']) / job['options']['bag_name']),
                'returncode': 130, 'message': 'interrupted'}
    except Exception as exc:  # an input error of the run (the map, the spec): named, no bag
        result = None
        data = {'bag': str(Path(job['options']['out']) / job['options']['bag_name']),
                'returncode': 2, 'message': f'{type(exc).__name__}: {exc}'}
    if result is not None:
        data = {'bag': str(result.bag), 'returncode': result.returncode,
                'message': result.message, 'results': result.results, 'status': result.status,
                'wall_s': result.wall_s, 'complete': result.complete, 'run_id': result.run_id,
                'metadata': {k: v for k, v in (result.metadata or {}).items()
                             if k in ('governor', 'mode', 'timing', 'recorder')}}
    write_atomic(Path(job['result']), json.dumps(data))
    return 0


def _document_of_bags(name, programme_path, unit, edition, settings, pairs, paths, opts,
                      out, started, graph_s, report):
    """Score the programme's bags (the results core), name the device under test, write
    results.json and the report."""
    from ..prequal.programme import programme_document, write_results
    phase = time.monotonic()
    recordings = []
    for (entry, request), bag in zip(pairs, paths):
        try:
            rec = Recording.from_file(bag)
        except ValueError as exc:  # a bag the run left unreadable or without its metadata
            rec = Recording(None, None, dict(request.metadata(mode=opts.mode),
                                             not_evaluable=f'bag unreadable: {exc}'),
                            path=str(bag))
        rec.id = entry['id']
        rec.group = entry['id'] if kind_of(request.test).grouped else ''
        recordings.append(rec)
    document, runs, sine_groups = programme_document(
        name, programme_path, unit, edition, settings, recordings,
        [str(p) for p in paths], head={'device_under_test': device_under_test(
            opts, [r.metadata for r in recordings])})
    document['timing_s'] = {'simulation': round(graph_s, 1), 'graph': round(graph_s, 1),
                            'scoring': round(time.monotonic() - phase, 2),
                            'total': round(time.monotonic() - started, 1)}
    write_results(out, document)
    if report:
        from ..prequal.report import write_report
        write_report(document, runs, sine_groups, out)
        document['timing_s']['total'] = round(time.monotonic() - started, 1)
        write_results(out, document)
    return document, runs, sine_groups


def device_under_test(opts, metadata):
    """The governor the runs were of: its kind, the names its runs recorded, the graph's
    mode and layout, and a PLC's address and map (with its SHA-256)."""
    names = sorted({str((m.get('governor') or {}).get('name')) for m in metadata
                    if (m.get('governor') or {}).get('name')})
    out = {'governor': opts.governor, 'names': names, 'mode': opts.mode,
           'layout': opts.layout, 'namespace': opts.namespace or '/'}
    if opts.governor == 'modbus':
        out['plc'] = _plc_of(opts)
    return out


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['ProgrammeAborted', 'bag_complete', 'device_under_test',
           'run_on_graph', 'select_tests']
