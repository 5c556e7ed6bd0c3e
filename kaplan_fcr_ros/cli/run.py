"""``kaplan-fcr run``: simulate one test in-process, score it and record it to a bag."""

import time

from ..core.status import exit_code, with_status
from ..errors import OutputError
from ..paths import claim_dir
from . import launch
from .options import (FME_HELP, T_FME, add_graph_options, add_test_options, bag_name,
                      check_run_outputs, evaluation_settings, run_request, write_json)
from .output import print_result, report_incomplete


def configure(subparsers):
    """Add the ``run`` parser and its options."""
    p = subparsers.add_parser('run', help='simulate one test in-process and record it to a bag')
    add_test_options(p)
    p.add_argument('--json', metavar='FILE', help='write the results JSON here')
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.set_defaults(func=execute)

    p.add_argument('--backend', default='inprocess', choices=('inprocess', 'ros'),
                   help='ros: the same as `kaplan-fcr launch`')
    add_graph_options(p)


def execute(args):
    """Run ``kaplan-fcr run``; returns the exit code."""
    if getattr(args, 'backend', 'inprocess') == 'ros':
        return launch.execute(args)
    from ..bag.writer import write_run
    from ..core.document import score_recordings
    from ..core.recording import Recording
    from ..sim.runner import simulate
    check_run_outputs(args)
    request = run_request(args)
    unit = request.unit
    started = time.monotonic()
    path = None
    try:
        result = simulate(request, label=request.test.name)[0]
        # Scored by the results core, as `score` scores the bag (one run: its own result).
        singles, sets, _members = score_recordings(
            [Recording.from_run(result)], evaluation_settings(args),
            lone_periods_as_runs=True, unit=unit)
        (scored,) = singles + sets  # a sine period is its own result (as `score` of its bag)
        score = with_status(scored.to_dict())
        # Claimed (created) before writing: another run at once takes the next name.
        path = claim_dir(args.out, bag_name(unit, request.test, request.op))
        try:
            write_run(path, result, results=score)
        except BaseException as exc:  # (a Ctrl-C after the bag was finished leaves it whole)
            if not any(path.iterdir()):
                path.rmdir()  # write_run removed the part it wrote: no empty bag left
            if isinstance(exc, OSError):  # the run is done: only its bag failed
                raise OutputError(path, exc.strerror or str(exc),
                                  f'{request.test.name} was simulated and scored '
                                  f'({score["status"]}); no part of its bag is kept',
                                  'free space (or raise the file size limit) and run it '
                                  'again') from None
            raise
    except KeyboardInterrupt:
        # write_run finishes a bag it has begun (or removes it on a second Ctrl-C)
        where = f'; the bag {path} is written whole' if path is not None and path.exists() \
            else ''
        return report_incomplete(args, request.test.name, args.edition, 'interrupted' + where)
    elapsed = time.monotonic() - started
    print(f'{request.test.name}: {result.t[-1] + 0.01:.0f} s simulated in {elapsed:.1f} s, '
          f'dP_theo {result.metadata["capacity_mw"]:.3f} MW')
    print_result(score)
    if args.json:
        write_json(args.json, [score], f'{request.test.name} was scored ({score["status"]}) '
                   f'and its bag written to {path}')
    print(f'bag: {path}')
    return exit_code([score], args.strict)
