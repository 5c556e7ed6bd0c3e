"""
What the commands share: the parser class, argparse types, option groups, and the checks and
conversions of parsed options (output paths, the unit, the run asked for, the evaluation
settings).

Every command module of :mod:`kaplan_fcr_ros.cli` builds its options from these, so that an
option that several commands take reads, checks and defaults the same way in each.
"""

import argparse
import json
import math
import re
from pathlib import Path

from ..errors import EXIT_INPUT, InputError
from ..signals.catalog import MAX_PERIOD_S, MIN_PERIOD_S
from ..signals.editions import DEFAULT_EDITION, available_editions
from ..unit_config import UnitConfig, parse_set

#: ROS 2 namespace: tokens of letters, digits and '_' (not starting with a digit), '/'
#: between them, an optional leading '/'.
NAMESPACE = re.compile(r'/?([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?')
AREA = re.compile(r'[A-Za-z0-9]{1,16}')


class Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (exit 2)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


# --- argparse types ------------------------------------------------------------------------

def number(low=-math.inf, high=math.inf, low_open=False, unit=''):
    """An argparse type: a finite float in [low, high] (``(low, high]`` with ``low_open``)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            bound = (f'more than {low:g} and at most {high:g}{unit}' if low_open
                     else f'{low:g} to {high:g}{unit}')
            raise argparse.ArgumentTypeError(f'{text!r}: expected a finite number, {bound}')
        return value
    return parse


def integer(low, high):
    """An argparse type: an integer in [low, high]."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f'{value}: expected {low} to {high}')
        return value
    return parse


def namespace(text):
    """An argparse type: a ROS 2 namespace (``g1``, ``/lab/g1``; empty = the root)."""
    if len(text) > 200 or not NAMESPACE.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f'{text[:60]!r}: expected a ROS namespace: letters, digits and _ in tokens that do '
            "not start with a digit, separated by single '/' (e.g. g1 or /lab/g1)")
    return text


def area(text):
    """An argparse type: a bidding area for TSO file names (``SE3``)."""
    if not AREA.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f'{text[:60]!r}: expected a bidding area of letters and digits, e.g. SE3')
    return text


def capacity(text):
    """An argparse type: a non-zero capacity dP_theo in MW (negative for FCR-D down)."""
    value = number(-1e5, 1e5, unit=' MW')(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f'{text!r}: expected a non-zero capacity in MW')
    return value


def edition_arg(text):
    """An argparse type: a shipped edition name or an edition YAML file."""
    if text in available_editions():
        return text
    if Path(text).suffix.lower() in ('.yaml', '.yml') and Path(text).is_file():
        return text
    raise argparse.ArgumentTypeError(f'{text!r}: expected one of '
                                     f'{", ".join(available_editions())} or an edition YAML file')


#: The help of every --t-fme: what FME is, and its default.
FME_HELP = ('time constant of the frequency measurement equipment (FME) the sine scoring '
            'assumes, s (default 1 s: the TSOs\' assumption for a test signal that bypasses '
            'the FME; 0: none)')
LOAD = number(0.0, 1.0, low_open=True, unit=' pu')
DROOP = number(0.0, 1.0, unit=' pu')
SECONDS = number(0.0, 86400.0, low_open=True, unit=' s')
T_FME = number(0.0, 60.0, unit=' s')
PERIOD = number(MIN_PERIOD_S, MAX_PERIOD_S, unit=' s')
DOMAIN_ID = integer(0, 232)
CAPACITY = capacity

#: Test options and their defaults when no ``--spec`` is given (``None`` in argparse, so that
#: an option given beside ``--spec`` can be refused).
TEST_DEFAULTS = {'load': 0.6, 'droop': 0.04, 'edition': DEFAULT_EDITION}


# --- option groups -------------------------------------------------------------------------

def add_strict(p, what='exit 1 when a requirement fails'):
    """``--strict``: what it makes exit 1 (``what``), and the exit codes otherwise."""
    p.add_argument('--strict', action='store_true',
                   help=f'{what} (default: 0 whatever the verdict; 3 when incomplete or not '
                        'evaluable in any case)')


def add_test_options(p):
    """The test a run simulates (``run``, ``launch``): a test name or ``--spec``, the
    operating point, the unit, the edition and where its bag goes."""
    p.add_argument('test', nargs='?', default=None,
                   help='fcr-n-step, fcr-d-up-ramp, fcr-d-down-ramp, fcr-n-sine:PERIOD, '
                        'fcr-d-up-sine:PERIOD, fcr-d-down-sine:PERIOD or replay:PATH (or '
                        '--spec)')
    p.add_argument('--spec', default=None, metavar='FILE|BAG',
                   help='the whole run from a run spec JSON or a recorded bag (re-run it '
                        'exactly); only --set and --stop may change it')
    p.add_argument('--stop', type=SECONDS, default=None, metavar='S',
                   help='cut the test signal after S seconds of sim time (a short run)')
    p.add_argument('--load', type=LOAD, default=None, metavar='Y0',
                   help='load setpoint as GV opening (pu), default 0.6')
    p.add_argument('--droop', type=DROOP, default=None, metavar='EP',
                   help="the tested product's droop in pu (0.04 = 4 %%), default 0.04")
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='enable FCR-N beside FCR-D at this droop (the combination tests)')
    p.add_argument('--endurance', action='store_true',
                   help='the endurance variant (15 min FCR-N holds, 900 s FCR-D hold)')
    p.add_argument('--unit', default=None, metavar='FILE', help='unit YAML (default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a dotted unit key, e.g. waterway.water_time_constant_s=0.8')
    p.add_argument('--edition', default=None, choices=available_editions(),
                   help=f'requirements edition (default {DEFAULT_EDITION})')
    p.add_argument('--out', default='runs', metavar='DIR', help='where bags go (default runs/)')
    add_strict(p)


def add_graph_options(p, plc=False):
    """How a run goes on the ROS 2 node graph (``launch``, ``run --backend ros``); ``plc``:
    also ``--governor modbus`` and its options (``launch``)."""
    p.add_argument('--mode', default='stepped', choices=('stepped', 'realtime'))
    p.add_argument('--layout', default='single', choices=('single', 'multi'),
                   help='all nodes in one process, or one process per node')
    if plc:
        p.add_argument('--governor', default='builtin',
                       choices=('builtin', 'external', 'modbus'),
                       help='external: wait for your own governor node instead; modbus: a '
                       'governor PLC over Modbus TCP (--map, real time only)')
        add_plc_options(p)
    else:
        p.add_argument('--governor', default='builtin', choices=('builtin', 'external'),
                       help='external: wait for your own governor node instead')
    p.add_argument('--settle', type=number(0.0, 600.0, unit=' s'), default=None, metavar='S',
                   help='hold the first frequency S seconds before the test signal; the unit '
                   'must be steady at its end (default 0; prequal --governor: 20)')
    p.add_argument('--namespace', default='', type=namespace,
                   help='namespace isolating this run')
    p.add_argument('--domain-id', type=DOMAIN_ID, default=None,
                   help='ROS_DOMAIN_ID of this run (0-232; 0-101 keeps its DDS ports '
                   "out of Linux's ephemeral port range)")
    p.add_argument('--watchdog', type=SECONDS, default=5.0, metavar='S',
                   help='fail when a peer does not answer a tick for this long (stepped)')
    p.add_argument('--governor-timeout', type=SECONDS, default=None, metavar='S',
                   help='real time: fail when the governor publishes nothing for this long '
                        '(default 1 s; with --governor modbus twice --plc-timeout, so that '
                        'the PLC bridge names a silent PLC first)')
    p.add_argument('--start-timeout', type=SECONDS, default=30.0, metavar='S',
                   help='fail when the graph is not complete after this long')
    p.add_argument('--network-interface', default='loopback', metavar='ADDR|all',
                   help='DDS sockets on loopback only (default), also on the interface with '
                   'this IPv4 address (a governor on another machine), or "all"')


def plc_io_limits(text):
    """``--plc-io-limits MEDIAN,P99,MAX`` (ms) -> the evaluator's ``plc_io_max_*`` (s)."""
    parts = text.split(',')
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(0 < v < 1e6 for v in values):
        raise argparse.ArgumentTypeError(f'{text!r}: expected three numbers of ms > 0, '
                                         'MEDIAN,P99,MAX, e.g. 5,20,100')
    return dict(zip(('plc_io_max_median_s', 'plc_io_max_p99_s', 'plc_io_max_s'),
                    (v / 1000 for v in values)))


def add_plc_options(p):
    """The PLC of ``--governor modbus`` (docs/plc.md)."""
    p.add_argument('--map', default=None, metavar='FILE',
                   help='--governor modbus: the PLC\'s register map (config/plc/example_map.yaml)')
    p.add_argument('--plc-host', default='127.0.0.1', metavar='ADDR',
                   help='the PLC\'s address (loopback unless given: kaplan-fcr soft-plc on this '
                   'machine)')
    p.add_argument('--plc-port', type=int, default=None, metavar='N',
                   help='the PLC\'s Modbus TCP port (default: the map\'s port)')
    p.add_argument('--plc-timeout', type=SECONDS, default=0.5, metavar='S',
                   help='fail the run when the PLC has not answered for this long')
    p.add_argument('--plc-io-limits', type=plc_io_limits, default=None, metavar='MS,MS,MS',
                   help='I/O round-trip gate: largest median, p99 and max in ms (default '
                   '5,20,100)')


def add_csv_options(p):
    """How a TSO CSV file is read (``score``, ``import-csv``): its test, capacity, period,
    units, time zone and what implausible samples do."""
    p.add_argument('--test', default=None, help='the test a CSV holds (default: from its name)')
    p.add_argument('--capacity', type=CAPACITY, default=None, metavar='MW',
                   help="the unit's dP_theo for a CSV's test (MW)")
    p.add_argument('--period', type=PERIOD, default=None, metavar='S',
                   help='sine period of a CSV when its name and headers do not say')
    p.add_argument('--fcr-n-capacity', type=CAPACITY, default=None, metavar='MW',
                   help='FCR-N dP_theo for Requirement 1b of a combination ramp CSV')
    p.add_argument('--power-unit', default=None, choices=('MW', 'kW'),
                   help='unit of a CSV\'s power columns without a units row (default MW)')
    p.add_argument('--timezone', default=None, metavar='TZ',
                   help="time zone of a CSV's DateTime, overriding the file name's (UTC, "
                        'UTC+01:00, CET...)')
    p.add_argument('--implausible', default='reject', choices=('reject', 'exclude'),
                   help='implausible samples make the test not evaluable (reject, default) '
                        'or are left out of scoring (exclude); either way they are listed')
    p.add_argument('--rated-power', type=float, default=None, metavar='MW',
                   help='the most power the unit delivers; samples beyond 1.1 x are '
                        'implausible')


# --- parsed options ------------------------------------------------------------------------

def check_out_dir(path, option='--out', shown=None):
    """Refuse an output folder that is a file or lies under one (before any work is done)."""
    path = Path(path)
    shown = shown or path
    for candidate in [path, *path.parents]:
        if candidate.exists():
            if not candidate.is_dir():
                where = 'is a file' if candidate == shown else f'lies under the file {candidate}'
                what = 'a directory' if shown == path else 'a file name in a directory'
                raise InputError(f'{option} {shown}: {where}; expected {what}')
            break
    return path


def check_out_file(path, option='--json'):
    """Refuse an output file that is a directory or lies under a file."""
    if path is None:
        return None
    path = Path(path)
    if path.is_dir():
        raise InputError(f'{option} {path}: is a directory; expected a file name')
    check_out_dir(path.parent, option, shown=path)
    return path


def check_run_outputs(args):
    """Paths and names a run writes to (``--out``, ``--json``), checked before anything runs."""
    check_out_dir(args.out)
    check_out_file(getattr(args, 'json', None))


def write_json(path, data, done='the work is done, its results are not kept'):
    """Write ``data`` as JSON to a checked output file, creating its folder; a failed write
    is an OutputError (exit 4) naming it, with ``done``, and leaves no partial file."""
    from ..output_files import write_atomic
    path = check_out_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(data, indent=1), done,
                 'free space (or raise the file size limit) and run the command again')


def slug(text):
    """``text`` as a file name: runs of anything but letters, digits and '.' become '_'."""
    return re.sub(r'[^A-Za-z0-9.]+', '_', text).strip('_')


def bag_name(unit, test, op):
    """The bag name of a run: the unit's name, the test (the kind for a replay), the load and
    the tested droop, as a :func:`slug` (``<unit>_fcr_n_step_Y0.6_Ep0.04``)."""
    from ..sim.spec import tested_droop
    droop = tested_droop(test, op)
    from ..kinds import kind_of
    kind = kind_of(test)
    name = f'{unit.get("unit.name")}_{kind.name if kind.from_file else test.name}'
    return slug(f'{name}_Y{op.load_gv:g}_Ep{droop:g}')


def unit_from_args(args):
    """The unit of ``--unit`` (default: the study unit) with the ``--set`` overrides."""
    unit = UnitConfig.load(args.unit)
    overrides = parse_set(getattr(args, 'set', None))
    return unit.with_overrides(overrides) if overrides else unit


def run_request(args):
    """
    The run ``run`` / ``launch`` are asked for: a test with its options, or ``--spec`` (a
    spec JSON or a bag: the recorded run, with ``--set`` and ``--stop`` applied). Fills in
    the options' defaults and the edition on ``args``.
    """
    from ..sim.runner import make_request
    if args.spec is None:
        if args.test is None:
            raise InputError('name a test (e.g. fcr-n-step) or give --spec FILE|BAG')
        for key, value in TEST_DEFAULTS.items():
            if getattr(args, key) is None:
                setattr(args, key, value)
        return make_request(args.test, args.load, args.droop, args.fcr_n_droop,
                            unit_from_args(args), args.edition, args.endurance,
                            stop_s=args.stop, settle_s=getattr(args, 'settle', None))
    from ..sim.spec import RunSpec
    given = [name for name, value in (
        ('TEST', args.test), ('--load', args.load), ('--droop', args.droop),
        ('--fcr-n-droop', args.fcr_n_droop), ('--endurance', args.endurance or None),
        ('--unit', args.unit), ('--edition', args.edition)) if value is not None]
    if given:
        raise InputError(f'--spec {args.spec} gives the whole run; {", ".join(given)} cannot '
                         'change it (only --set, --stop and --settle can)')
    spec = RunSpec.load(args.spec)
    if args.set:
        unit = spec.unit_config().with_overrides(parse_set(args.set))
        spec = spec.with_(unit=unit.to_dict(), characteristic=str(unit.characteristic_path))
    if args.stop is not None:
        spec = spec.with_(options={'stop_s': args.stop})
    if getattr(args, 'settle', None) is not None:
        spec = spec.with_(options={'settle_s': args.settle or None})
    request = spec.to_request()
    args.edition = request.edition
    return request


def evaluation_settings(args):
    """The evaluation settings of ``--t-fme`` and ``--fme-in-loop`` (refused together)."""
    from ..evaluation.settings import EvaluationSettings
    in_loop = bool(getattr(args, 'fme_in_loop', False))
    t_fme = getattr(args, 't_fme', None)
    if in_loop and t_fme:
        raise InputError(f'--fme-in-loop with --t-fme {t_fme:g}: the FME is either in the '
                         'loop (no F_FME correction) or bypassed (T_FME applied), not both')
    return EvaluationSettings().with_(t_fme_s=t_fme, fme_in_loop=in_loop or None)


def csv_read_options(args):
    """The keyword arguments of the CSV readers from ``add_csv_options``' options."""
    from ..evaluation.plausibility import PlausibilitySettings
    return {'power_unit': args.power_unit, 'timezone': args.timezone,
            'plausibility': PlausibilitySettings(action=args.implausible,
                                                 rated_power_mw=args.rated_power)}
