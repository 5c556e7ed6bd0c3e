"""
Every example of README.md and of the pages in docs/ runs as written, in the order a reader
meets it.

The fenced ``sh`` and ``python`` blocks are extracted from README.md, then from the pages of
docs/ in PAGES order (the order the README sends a reader through them; a page not listed there
comes after them, by name), and run in one session in a scratch folder that holds what a clone holds (a copy of the tracked tree, with `.venv` a link to the
environment this test runs in), so the examples' outputs (runs/, prequal/, field/, ...) never
land in the repository. Each `sh` line runs in bash from that folder with the venv's bin first
on PATH; what a line exports (`export ...`, `. .venv/bin/activate`) carries over to the next
lines, lines ending in `&` are started in the background and stopped when the README is done.
Each line must exit with the code the README documents (0 unless stated) and, where cheap, show
one fact the README states about its output. `python` blocks run with the venv's python.

No example runs twice: a page repeats the commands that make what its own examples read (so
that a reader can start on that page), and a command line (its trailing comment aside) or a
python block already run earlier in the session is skipped, with a note in the log. docs/cli.md
is not read for examples: it is the CLI reference generated from the parser (usage text, not
commands to run).

ROS isolation (the only changes made to the text before it runs): every command gets
`ROS_DOMAIN_ID` = KFR_TEST_DOMAIN_BASE + 70 and `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`
(a block's own `export` still wins, as for a reader); an explicit domain id in an example
(`domain_id=42`, `--domain-id N`) becomes base + 71, and an explicit namespace (`--namespace
g1`, `__ns:=/g1`, `namespace='g1'`) gets the prefix KFR_TEST_NS_PREFIX (default ``r_``), so
parallel test sessions on one machine cannot see each other.

The environment also gets KFR_CLAIM_WAIT_S=0.3 (test/conftest.py): a launch listens 0.3 s
instead of 2 s for another graph in its namespace before it claims it, as nothing else shares
the domain above.

Not run: the two `make` commands at the top (`make demo`, `make test`): they are what CI runs,
and `make test` would run this test again. Run for a bounded time (BOUNDED below, with the
reason each): started exactly as written, checked to start correctly (its up-front expected
wall time line on stderr), left to work (a launch until its bag holds RECORDED_TICKS frequency
samples, a programme WORK_S after it said it starts simulating), then interrupted with SIGINT
like Ctrl-C: the documented exit code of an interrupted run is 3, and what it recorded is
readable (the bag opens with the `mcap` reader and our reader without a warning; a
programme's `results.json` says `incomplete`).

The blocks depend on each other (a command scores what an earlier one wrote), so run this file
as a whole: ``.venv/bin/python -m pytest -q test/test_readme.py`` (several minutes).
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml

from conftest import claim_env, domain_base

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
DOCS = ROOT / 'docs'
#: The docs pages in the order their examples run (after the README's): a page that reads what
#: another page's examples write comes after it. Pages not listed run after these, by name.
PAGES = ('programme.md', 'studies.md', 'field_data.md', 'identify.md', 'unit_file.md',
         'bags.md', 'ros_graph.md', 'governor.md', 'choices.md')
#: Pages whose fenced blocks are not examples (the reference generated from the parser).
NOT_EXAMPLES = ('cli.md',)

BASE_DOMAIN = domain_base()
README_DOMAIN = BASE_DOMAIN + 70       # ROS_DOMAIN_ID of every command
EXPLICIT_DOMAIN = BASE_DOMAIN + 71     # replaces a domain id written in an example
NS_PREFIX = os.environ.get('KFR_TEST_NS_PREFIX', 'r_')

LINE_TIMEOUT_S = 900        # a line that runs to completion (a full prequal on a loaded machine)
START_TIMEOUT_S = 180       # a bounded line must say its expected wall time within this
INTERRUPT_TIMEOUT_S = 120   # and end this long after SIGINT
RECORDED_TICKS = 100        # a bounded launch is interrupted once its bag holds this many
WORK_S = 1.0                # a bounded programme this long after its expected-wall-time line

# Lines not run at all (matched as the start of the command), with the reason.
NOT_RUN = {
    'make demo': 'what CI runs (the whole programme); `kaplan-fcr prequal` below runs it',
    'make test': 'what CI runs (the whole suite, this test included)',
}

PREQUAL_START = r'prequal \w+: \d+ runs .*expected wall time about'
GRAPH_START = (r'prequal \w+ on the graph \(\w+ governor, .*\): \d+ runs, .*expected wall time '
               r'about')
LAUNCH_START = r'\d+ ticks \(.* of signal\); expected wall time about'

# Lines run for a bounded time (matched as the start of the command): reason, and the stderr
# line that shows it started correctly. Everything else runs to completion.
BOUNDED = {
    'kaplan-fcr prequal --edition 2023 --t-fme 0':
        ('a second full programme (32 runs, minutes); `kaplan-fcr prequal` runs it fully',
         PREQUAL_START),
    'kaplan-fcr prequal --set waterway.compensation_time_constant_s=1.2387':
        ('a third full programme', PREQUAL_START),
    'kaplan-fcr prequal --unit identify/g1/unit.yaml --measured measured.json':
        ('a fourth full programme (the measured results are checked before anything runs)',
         PREQUAL_START),
    'kaplan-fcr prequal --governor external --namespace vendor --out prequal/vendor':
        ('the study programme against the example governor on the graph (7.5 h of signal); '
         'test_ros_programme runs programmes against a governor node and a PLC', GRAPH_START),
    'kaplan-fcr launch fcr-d-up-ramp --load 0.45 --layout multi':
        ('17.5 min of signal through five processes at about 400 ticks/s (4-5 min)',
         LAUNCH_START),
    'kaplan-fcr launch fcr-n-step --load 0.6 --droop 0.0133 --mode realtime':
        ('a real-time 21-minute step', LAUNCH_START),
    'kaplan-fcr launch fcr-n-sine:20 --load 0.75 --droop 0.04 --mode realtime':
        ('a real-time sine over Modbus to the soft PLC (docs/plc.md; 140 s, whose timing gate '
         'a loaded machine fails): test_ros_plc runs a whole shorter one (fcr-n-sine:5)',
         LAUNCH_START),
    'kaplan-fcr launch replay:bags/grid_frequency_1h':
        ('a 1 h replay through the graph', LAUNCH_START),
    'kaplan-fcr launch fcr-n-sine:40 --load 0.75 --governor external':
        ('280 s of signal through the example governor, a Python node answering each tick '
         '(about 30 s); test_ros_graph runs the example governor through a whole sine test',
         LAUNCH_START),
    'kaplan-fcr run fcr-n-step --backend ros':
        ('a 21-minute step through the graph (2-3 min); the same launcher as '
         '`kaplan-fcr launch fcr-n-sine:40`, which runs fully', LAUNCH_START),
    'from kaplan_fcr_ros.ros.launcher import launch':
        ('27.5 min of signal through five processes (about 7 min)', LAUNCH_START),
}

# Exit codes other than 0 that the README documents for a line (start of the command).
EXPECTED_CODE = {
    # README, section 2: the example campaign's one sine period is not evaluable as a set.
    'kaplan-fcr score --manifest examples/campaign.yaml': 3,
    # docs/governor.md: a dry run of a step cut 5 s after its step: its holds not evaluable.
    'kaplan-fcr prequal --governor external --namespace vendor --programme': 3,
}

# One fact of the output the README states, per line (start of the command): a regex the
# combined stdout + stderr must match, or a function of (output, scratch folder).
FLOW_STD = r'flow_std_pu\s+(0\.\d+) pu'


def _replay_flow_std(output, clone):
    # README, "Replay": on the study unit at Y0 = 0.6 the flow's standard deviation is
    # 0.0527 pu at 1.33 % FCR-N droop (four digits stated: within 0.00005).
    match = re.search(FLOW_STD, output)
    assert match, 'no flow_std_pu row'
    assert abs(float(match.group(1)) - 0.0527) <= 0.00005, match.group(0)


def _bag_written(output, clone):
    # README: `run` (and `launch`) writes the bag and names it; it opens with the MCAP reader.
    match = re.search(r'(?m)^bag: (\S+)$', output)
    assert match, 'no "bag: PATH" line'
    check_bag_readable(clone / match.group(1))


def _capacity_json(output, clone):
    # README: `unit capacity` prints {"capacity_mw": ...}; an FCR-D capacity is positive and
    # below the rated power (48 MW study unit).
    record = json.loads(output.strip().splitlines()[-1])
    assert 0 < record['capacity_mw'] < 48, record


def _unit_yaml(output, clone):
    # README, "The unit file": `unit show` is the resolved unit YAML with every section.
    import yaml
    document = yaml.safe_load(output)
    for key in ('unit', 'waterway', 'guide_vane_servo', 'runner_servo', 'governor'):
        assert key in document, key


def _prequal_written(output, clone):
    # README, "Two commands": prequal writes prequal/<unit>_<edition>/ with results.json,
    # report.html and one bag per test in bags/ (the study programme: 32 tests).
    out = clone / 'prequal' / 'study_unit_2025'
    assert (out / 'report.html').is_file()
    document = json.loads((out / 'results.json').read_text())
    assert document.get('complete', True) is not False
    assert len([p for p in (out / 'bags').iterdir() if (p / 'metadata.yaml').is_file()]) == 32


def _export_names(output, clone):
    # README: export-csv names files by the TSO pattern plus the operating point after the date.
    names = sorted(p.name for p in (clone / 'field').glob('*.csv'))
    for part in ('_Y0.6_Ep0.0133.csv', '_Y0.45_Ep0.04.csv', '_Y0.75_Ep0.04.csv'):
        assert any(n.endswith(part) for n in names), (part, names)


def _identify_written(output, clone):
    # README: identify --out DIR receives unit.yaml, identify.json and identify.html.
    out = clone / 'identify' / 'g1'
    for name in ('unit.yaml', 'identify.json', 'identify.html'):
        assert (out / name).is_file(), name
    parameters = json.loads((out / 'identify.json').read_text())['parameters']
    assert set(parameters) == {'waterway.water_time_constant_s',
                               'guide_vane_servo.time_constant_s'}


def _static_droop_4pc(output, clone):
    droops = [float(v) for v in re.findall(r'(?m)^static_droop_(?:gv|power): ([0-9.eE+-]+)$',
                                           output)]
    assert len(droops) == 2, output[-2000:]
    assert min(abs(d / 0.04 - 1.0) for d in droops) <= 0.05, droops
    assert re.search(r'(?m)^restored: True$', output) and 'governor conforms' in output


def _tuned_reproduced(output, clone):
    # README, "Comparing tunings and tuning the governor": prequal --unit of the tuned unit
    # file gives the margins tune reported for it (the same 6-decimal results rows).
    def margins(path):
        doc = json.loads(path.read_text())
        return {(t['id'], r['requirement'], r['quantity']): r['margin'] for t in doc['tests']
                for r in t['results'] if r['passed'] is not None}
    assert margins(clone / 'prequal' / 'tuned' / 'results.json') == \
        margins(clone / 'tune' / 'short' / 'cases' / 'tuned' / 'results.json')


FACTS = {
    # README: the summary says per product whether the unit prequalifies.
    # (docs/programme.md: the short programme is not a complete test set, so its FCR-N line
    # may say incomplete instead of yes or no.)
    'kaplan-fcr prequal --programme':
        r'(?m)^fcr-n\s+(prequalified: (yes|no)|.*\bincomplete\b)',
    'kaplan-fcr prequal': _prequal_written,
    # docs/governor.md: the dry run's one step, run against the example governor and named.
    'kaplan-fcr prequal --governor external --namespace vendor --programme':
        r'\[1/1\] 1_fcr-n-step: not evaluable',
    'kaplan-fcr run replay:': _replay_flow_std,
    'kaplan-fcr run ': _bag_written,
    'kaplan-fcr unit capacity': _capacity_json,
    'kaplan-fcr unit show >': None,
    'kaplan-fcr unit show': _unit_yaml,
    'kaplan-fcr score prequal/study_unit_2025/bags/': r'gain and phase of F\(jw\)',
    'kaplan-fcr export-csv field/bags': _export_names,
    'kaplan-fcr identify': _identify_written,
    # README: with --droop one of the static droops is within 5 % of it; the governor is left
    # where it started (`restored: True`); the check says whether it conforms.
    'kaplan-fcr check-governor --namespace g2 --droop 0.04': _static_droop_4pc,
    'kaplan-fcr check-governor': r'(?m)^restored: True$',
    'kaplan-fcr launch': _bag_written,
    # README: compare prints one column per case and the smallest margin of each; tune says
    # both smallest margins; the tuned unit file reproduces them through prequal.
    'kaplan-fcr compare': r'(?m)^all\s+smallest margin(\s+[-+]\d\.\d{3}( F)?){4}\s*$',
    'kaplan-fcr tune': r'smallest margin: start [-+]\d\.\d{4}, tuned [-+]\d\.\d{4}',
    'kaplan-fcr prequal --unit tune/short/tuned_unit.yaml': _tuned_reproduced,
}


# ---------------------------------------------------------------------------------------------
# Reading the README

def readme_blocks(text=None):
    """Fenced sh and python blocks: (language, first line number of the body, body)."""
    text = README.read_text() if text is None else text
    blocks = []
    for match in re.finditer(r'^```(sh|python)[ \t]*\n(.*?)^```', text, re.M | re.S):
        line = text.count('\n', 0, match.start(2)) + 1
        blocks.append((match.group(1), line, match.group(2)))
    return blocks


def pages():
    """The files whose examples run, in order: README.md, then the docs pages (PAGES order)."""
    found = sorted(p.name for p in DOCS.glob('*.md') if p.name not in NOT_EXAMPLES)
    ordered = [name for name in PAGES if name in found]
    ordered += [name for name in found if name not in ordered]
    return [README] + [DOCS / name for name in ordered]


def example_blocks():
    """Every page's blocks, in run order: (page as a relative path, language, line, body)."""
    return [(str(page.relative_to(ROOT)), language, line, body) for page in pages()
            for language, line, body in readme_blocks(page.read_text())]


def run_once_key(command):
    """What makes two command lines the same example: the command without its comment."""
    return ' '.join(re.sub(r'\s+#[^\'"]*$', '', command).split())


def sh_commands(body, first_line):
    """The command lines of an sh block (continuations joined): (line number, command)."""
    commands, pending, start = [], '', None
    for number, line in enumerate(body.splitlines(), first_line):
        if start is None:
            start = number
        if line.rstrip().endswith('\\'):
            pending += line.rstrip()[:-1] + ' '
            continue
        command = (pending + line).strip()
        pending, begun, start = '', start, None
        if command and not command.startswith('#'):
            commands.append((begun, command))
    return commands


def _lookup(table, command):
    """The entry of ``table`` whose key is the longest prefix of ``command``."""
    keys = [k for k in table if command.startswith(k)]
    return table[max(keys, key=len)] if keys else KeyError


def isolate(text):
    """The ROS isolation substitutions (module docstring); nothing else is changed."""
    text = re.sub(r'\bdomain_id=\d+', f'domain_id={EXPLICIT_DOMAIN}', text)
    text = re.sub(r'--domain-id[ =]\d+', f'--domain-id {EXPLICIT_DOMAIN}', text)

    def prefixed(match):
        name = match.group(2)
        return match.group(1) + (name if name.startswith(NS_PREFIX) else NS_PREFIX + name)
    text = re.sub(r"(--namespace[ =]/?|__ns:=/|namespace=')([A-Za-z][A-Za-z0-9_]*)",
                  prefixed, text)
    return text


def without_comment(command):
    """``command`` without a trailing shell comment (a ``#`` after a blank, outside quotes;
    the comment itself may hold quotes: "# the map's port")."""
    quote = None
    for i, c in enumerate(command):
        if quote:
            quote = None if c == quote else quote
        elif c in '\'"':
            quote = c
        elif c == '#' and (i == 0 or command[i - 1].isspace()):
            return command[:i].rstrip()
    return command.rstrip()


def background(command):
    """The command without its trailing `&` when it is a background line, else None."""
    stripped = without_comment(command)
    if stripped.endswith('&') and not stripped.endswith('&&'):
        return stripped[:-1].rstrip()
    return None


# ---------------------------------------------------------------------------------------------
# The scratch clone and the session that runs the examples in order

def _tree_files():
    """What a clone has: the tracked (and new, not ignored) files of the working tree."""
    try:
        listed = subprocess.run(['git', 'ls-files', '-z', '--cached', '--others',
                                 '--exclude-standard'], cwd=ROOT, capture_output=True,
                                check=True).stdout.decode().split('\0')
        return [p for p in listed if p and (ROOT / p).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {'.git', '.venv', 'runs', 'prequal', 'field', 'csv', 'campaign', 'identify'}
        return [str(p.relative_to(ROOT)) for p in ROOT.rglob('*')
                if p.is_file() and not skip & set(p.relative_to(ROOT).parts)
                and '__pycache__' not in p.parts]


def _venv():
    if sys.prefix != sys.base_prefix:
        return Path(sys.prefix)
    return ROOT / '.venv'


def _top_level(path):
    return {p.name for p in path.iterdir() if p.name not in ('.pytest_cache', '__pycache__')}


def check_bag_readable(path):
    """A bag opens with the `mcap` reader and with ours (no cut-short warning) and holds data."""
    from mcap.reader import make_reader

    from kaplan_fcr_ros.bag.reader import read_bag
    files = sorted(Path(path).glob('*.mcap'))
    assert files, f'{path}: no .mcap file'
    counted = 0
    for file in files:
        with open(file, 'rb') as stream:
            summary = make_reader(stream).get_summary()
            assert summary is not None, f'{file}: no summary'
            counted += sum(summary.statistics.channel_message_counts.values())
    assert counted > 0, f'{path}: no messages'
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        bag = read_bag(path)
    frequency = [t for t in bag.topics if t.endswith('/fcr/frequency')]
    assert frequency and len(bag.topics[frequency[0]][1]) > 0, f'{path}: no fcr/frequency'


def recorded_ticks(bag):
    """fcr/frequency samples a bag being recorded holds (its metadata.yaml, kept current)."""
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
        topics = info['rosbag2_bagfile_information']['topics_with_message_count']
        return max([int(t['message_count']) for t in topics
                    if t['topic_metadata']['name'].endswith('/fcr/frequency')] or [0])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return 0


def run_in_group(argv, cwd, env, where):
    """subprocess.run in a process group of its own, the whole group killed on a timeout."""
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=LINE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        raise AssertionError(f'{where}: still running after {LINE_TIMEOUT_S} s\n'
                             f'{(stdout + stderr)[-3000:]}') from None
    return subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)


class Session:
    def __init__(self, clone):
        self.clone = clone
        self.env = dict(os.environ)
        self.env.pop('VIRTUAL_ENV', None)
        self.env.update({
            'PATH': f'{clone / ".venv" / "bin"}{os.pathsep}{os.environ.get("PATH", "")}',
            'ROS_DOMAIN_ID': str(README_DOMAIN),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'PYTHONUNBUFFERED': '1',
            'PWD': str(clone),
            **claim_env(),
        })
        self.background = []
        self.counter = 0
        self.log = []
        self.seen = {}  # example -> where it ran (no example runs twice)

    def _scratch(self, suffix):
        self.counter += 1
        folder = self.clone.parent / 'readme_io'
        folder.mkdir(exist_ok=True)
        return folder / f'{self.counter:03d}{suffix}'

    def _bags(self):
        return {p.parent for p in self.clone.rglob('metadata.yaml')}

    def _results(self):
        return set(self.clone.rglob('results.json'))

    # -- one sh line -------------------------------------------------------------------------
    def _already_run(self, where, key):
        """True (and logged) when this example ran earlier in the session."""
        if key in self.seen:
            self.log.append(f'{where}: not run again (run at {self.seen[key]})')
            return True
        self.seen[key] = where.split(': ', 1)[0]
        return False

    def run_sh(self, number, command, page='README.md'):
        where = f'{page}:{number}: {command}'
        if self._already_run(where, ('sh', run_once_key(command))):
            return
        if _lookup(NOT_RUN, command) is not KeyError:
            self.log.append(f'{where}: not run ({_lookup(NOT_RUN, command)})')
            return
        text = isolate(command)
        bg = background(text)
        if bg is not None:
            log = self._scratch('.background.log')
            with open(log, 'w') as stream:
                proc = subprocess.Popen(['bash', '-c', 'exec ' + bg], cwd=self.clone,
                                        env=self.env, stdout=stream, stderr=subprocess.STDOUT,
                                        start_new_session=True)
            self.background.append((proc, log, where))
            time.sleep(2.0)
            assert proc.poll() is None, f'{where}: ended at once:\n{log.read_text()}'
            self.log.append(f'{where}: started in the background (pid {proc.pid})')
            return
        bounded = _lookup(BOUNDED, command)
        if bounded is not KeyError:
            self._bounded(where, ['bash', '-c', 'exec ' + text], bounded, code=3)
            return
        env_file = self._scratch('.env')
        script = f'{text}\n__kfr_rc=$?\nenv -0 > {env_file}\nexit $__kfr_rc\n'
        started = time.monotonic()
        done = run_in_group(['bash', '-c', script], self.clone, self.env, where)
        elapsed = time.monotonic() - started
        output = done.stdout + done.stderr
        expected = _lookup(EXPECTED_CODE, command)
        expected = 0 if expected is KeyError else expected
        self.log.append(f'{where}: exit {done.returncode} in {elapsed:.1f} s')
        assert done.returncode == expected, (
            f'{where}: exit code {done.returncode}, the README documents {expected}\n'
            f'{output[-4000:]}')
        if env_file.exists():  # exports and `. .venv/bin/activate` carry over
            pairs = [item.split('=', 1) for item in env_file.read_text().split('\0') if '=' in item]
            self.env = {k: v for k, v in pairs if k not in ('_', 'SHLVL', '__kfr_rc')}
        self._check_fact(where, command, output)

    def _check_fact(self, where, command, output):
        fact = _lookup(FACTS, command)
        if fact is KeyError or fact is None:
            return
        if callable(fact):
            try:
                fact(output, self.clone)
            except AssertionError as error:
                raise AssertionError(f'{where}: {error}\n{output[-3000:]}') from None
        else:
            assert re.search(fact, output), f'{where}: no {fact!r} in\n{output[-3000:]}'

    # -- a bounded line ----------------------------------------------------------------------
    def _bounded(self, where, argv, bounded, code):
        reason, started_pattern = bounded
        bags_before, results_before = self._bags(), self._results()
        out_log, err_log = self._scratch('.stdout'), self._scratch('.stderr')
        with open(out_log, 'w') as out, open(err_log, 'w') as err:
            proc = subprocess.Popen(argv, cwd=self.clone, env=self.env, stdout=out, stderr=err,
                                    start_new_session=True)
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while not re.search(started_pattern, err_log.read_text()):
                assert proc.poll() is None, (
                    f'{where}: ended (exit {proc.returncode}) before it said its expected wall '
                    f'time:\n{err_log.read_text()[-3000:]}{out_log.read_text()[-2000:]}')
                assert time.monotonic() < deadline, (
                    f'{where}: no expected-wall-time line within {START_TIMEOUT_S} s:\n'
                    f'{err_log.read_text()[-3000:]}')
                time.sleep(0.2)
            # let it work: ticks recorded (a launch), runs being simulated (a programme)
            if started_pattern in (LAUNCH_START, GRAPH_START):  # a graph run under way
                self._wait_for_ticks(where, bags_before, proc, err_log)
            else:
                time.sleep(WORK_S)
            assert proc.poll() is None, (
                f'{where}: ended early (exit {proc.returncode}):\n{err_log.read_text()[-3000:]}')
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the group
            proc.wait(timeout=INTERRUPT_TIMEOUT_S)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        output = out_log.read_text() + err_log.read_text()
        self.log.append(f'{where}: bounded ({reason}); exit {proc.returncode} after SIGINT')
        assert proc.returncode == code, (
            f'{where}: exit {proc.returncode} after SIGINT, expected {code} (interrupted)\n'
            f'{output[-3000:]}')
        new_bags = self._bags() - bags_before
        new_results = self._results() - results_before
        assert new_bags or new_results, f'{where}: nothing recorded\n{output[-3000:]}'
        for bag in new_bags:
            check_bag_readable(bag)
        for path in new_results:
            document = json.loads(path.read_text())
            assert document.get('status') == 'incomplete' or document.get('complete') is False, (
                f'{where}: {path} does not say it is incomplete')
        return output

    def _wait_for_ticks(self, where, bags_before, proc, err_log):
        """Until a new bag's metadata.yaml counts RECORDED_TICKS fcr/frequency samples."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while max([recorded_ticks(b) for b in self._bags() - bags_before] or [0]) < \
                RECORDED_TICKS:
            assert proc.poll() is None, (
                f'{where}: ended (exit {proc.returncode}) before it recorded '
                f'{RECORDED_TICKS} ticks:\n{err_log.read_text()[-3000:]}')
            assert time.monotonic() < deadline, (
                f'{where}: fewer than {RECORDED_TICKS} ticks recorded within '
                f'{START_TIMEOUT_S} s:\n{err_log.read_text()[-3000:]}')
            time.sleep(0.3)

    # -- one python block --------------------------------------------------------------------
    def run_python(self, number, body, page='README.md'):
        where = f'{page}:{number}: python block'
        if self._already_run(where, ('python', body.strip())):
            return
        script = self._scratch('.py')
        script.write_text(isolate(body))
        python = str(self.clone / '.venv' / 'bin' / 'python')
        bounded = _lookup(BOUNDED, body.lstrip())
        if bounded is not KeyError:
            # launch() returns (it does not raise) when interrupted: the block prints the
            # launcher's 130 (interrupted), complete False and the bag, and exits 0.
            output = self._bounded(where, [python, str(script)], bounded, code=0)
            assert re.search(r'(?m)^130 False ', output), f'{where}: printed\n{output[-3000:]}'
            return
        done = run_in_group([python, str(script)], self.clone, self.env, where)
        self.log.append(f'{where}: exit {done.returncode}')
        assert done.returncode == 0, f'{where}: exit {done.returncode}\n{done.stderr[-4000:]}'

    def close(self):
        for proc, log, where in self.background:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
            self.log.append(f'{where}: background line ended (exit {proc.returncode})')


BLOCKS = example_blocks()


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    clone = tmp_path_factory.mktemp('readme') / 'kaplan_fcr_ros'
    clone.mkdir()
    for name in _tree_files():
        target = clone / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)
    (clone / '.venv').symlink_to(_venv(), target_is_directory=True)
    before = _top_level(ROOT)
    session = Session(clone)
    yield session
    session.close()
    print('\n'.join(session.log))
    # The examples' outputs landed in the scratch folder, not in the repository.
    assert _top_level(ROOT) - before == set()


def _block_id(page, language, line):
    name = Path(page).stem
    return f'{language}-L{line}' if page == 'README.md' else f'{name}-{language}-L{line}'


@pytest.mark.parametrize('page,language,line,body', BLOCKS,
                         ids=[_block_id(p, lang, line) for p, lang, line, _ in BLOCKS])
def test_readme_example(session, page, language, line, body):
    if language == 'python':
        session.run_python(line, body, page)
        return
    for number, command in sh_commands(body, line):
        session.run_sh(number, command, page)


# ---------------------------------------------------------------------------------------------
# Cheap checks of the README text and of the tables above (they must not go stale)

def test_bounded_and_special_lines_are_in_the_readme():
    # ... or in a docs page: every entry of the tables above matches an example somewhere.
    commands = [c for _page, lang, line, body in BLOCKS if lang == 'sh'
                for _n, c in sh_commands(body, line)]
    commands += [body.lstrip() for _page, lang, _line, body in BLOCKS if lang == 'python']
    for table in (NOT_RUN, BOUNDED, EXPECTED_CODE, FACTS):
        for key in table:
            assert any(c.startswith(key) for c in commands), (
                f'{key!r}: not in README.md nor in docs/')


def test_readme_starts_with_the_make_commands_and_the_venv():
    # The README's quick start: its first example is the two make commands exactly as the
    # Makefile has them (.ci/run calls `make test`), and activating the venv comes right after,
    # before any kaplan-fcr command.
    first, second = [body for lang, _line, body in readme_blocks() if lang == 'sh'][:2]
    commands = [c.split('#')[0].strip() for _n, c in sh_commands(first, 1)]
    assert commands == ['make demo', 'make test']
    makefile = (ROOT / 'Makefile').read_text()
    assert re.search(r'(?m)^demo:', makefile) and re.search(r'(?m)^test:', makefile)
    assert 'make test' in (ROOT / '.ci' / 'run').read_text()
    assert [c for _n, c in sh_commands(second, 1)] == ['. .venv/bin/activate']


def test_no_example_runs_twice_and_repeats_are_recognised():
    # A repeated line (another comment, other spacing) is the same example; another option is not.
    assert run_once_key('kaplan-fcr prequal   # the study') == run_once_key('kaplan-fcr prequal')
    assert run_once_key('kaplan-fcr prequal --edition 2023') != run_once_key('kaplan-fcr prequal')
    session = Session.__new__(Session)
    session.seen, session.log = {}, []
    assert not session._already_run('README.md:5: kaplan-fcr prequal', ('sh', 'kaplan-fcr prequal'))
    assert session._already_run('docs/programme.md:9: kaplan-fcr prequal',
                                ('sh', 'kaplan-fcr prequal'))
    assert session.log == ['docs/programme.md:9: kaplan-fcr prequal: not run again '
                           '(run at README.md:5)']


def test_every_docs_page_with_examples_is_read():
    # The docs pages' examples are part of the session: README.md first, then PAGES in order;
    # the generated CLI reference is not read for examples.
    names = [str(p.relative_to(ROOT)) for p in pages()]
    assert names[0] == 'README.md'
    assert 'docs/cli.md' not in names
    listed = [n for n in names[1:] if Path(n).name in PAGES]
    assert listed == [f'docs/{n}' for n in PAGES if (DOCS / n).exists()]
    assert {page for page, *_ in BLOCKS} >= {'README.md', 'docs/programme.md',
                                              'docs/field_data.md', 'docs/governor.md'}


def test_readme_names_only_files_a_clone_has():
    # README.md and every docs page (the generated CLI reference too).
    for page in [README] + sorted(DOCS.glob('*.md')):
        name = page.relative_to(ROOT)
        text = page.read_text()
        assert '../shared' not in text, name
        assert not re.search(r'(?<![\w/])reference/', text), (
            f'{name}: reference/... is not in the repository')
        # Every repository path in backticks exists (placeholders and globs aside).
        prefixes = ('config/', 'docs/', 'examples/', 'tools/', 'bench/', 'launch/', 'bags/',
                    'kaplan_fcr_ros/', 'test/')
        for path in re.findall(r'`([^`\s]+)`', text):
            path = path.rstrip('.,;:')
            if not path.startswith(prefixes) or re.search(r'[*<>]|\.\.\.|[A-Z]{4,}', path):
                continue
            assert (ROOT / path).exists(), f'{name} names {path}, which the repository lacks'
        # Every relative markdown link to a page resolves (docs/cli.md: written beside this).
        for target in re.findall(r'\]\(([^)#\s]+\.md)(?:#[^)]*)?\)', text):
            if target.endswith('cli.md'):
                continue
            assert (page.parent / target).exists(), f'{name} links {target}, which is missing'


def test_sh_parsing():
    # The extraction itself: continuations joined, comments and blank lines dropped,
    # background lines recognised, isolation substitutions.
    body = 'a \\\n  b  # note\n\n# only a comment\nc --ros-args -r __ns:=/g1 &\n'
    assert sh_commands(body, 10) == [(10, 'a    b  # note'), (14, 'c --ros-args -r __ns:=/g1 &')]
    assert background('c --ros-args -r __ns:=/g1 &') == 'c --ros-args -r __ns:=/g1'
    assert background('a && b') is None
    # docs/plc.md: a comment with an apostrophe after the `&` (was run in the foreground,
    # and the line waited for the soft PLC, which runs until stopped)
    assert background("kaplan-fcr soft-plc &   # on 127.0.0.1:5020 (the map's port)") == \
        'kaplan-fcr soft-plc'
    assert background("echo '#x' &") == "echo '#x'"
    assert background("echo 'a & # b'") is None
    assert isolate('x --namespace g1 y') == f'x --namespace {NS_PREFIX}g1 y'
    assert isolate("launch(r, namespace='g1', domain_id=42)") == (
        f"launch(r, namespace='{NS_PREFIX}g1', domain_id={EXPLICIT_DOMAIN})")
