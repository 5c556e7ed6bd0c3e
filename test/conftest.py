"""
Shared, session-scoped fixtures: runs that several test files need are simulated once.

Why: a full-length run costs seconds (an FCR-D ramp is 165 000 ticks, an FCR-N step 126 000),
and the same runs were simulated again in every file that needed them (the fcr-n-sine:10 run
at Y0 = 0.75, 4 % in four files, the ramp at 0.45 / 8 % in two, ...). The fixtures here are
the same calls the files made (same arguments, same code path), so every assertion sees the
numbers it saw before; they are only made once per pytest session.

- ``sine10_run``: ``simulate(make_request('fcr-n-sine:10', 0.75, 0.04))`` (20 000 ticks). Each
  test gets its own deep copy, so a test that changes the result (its metadata, say) cannot
  change what the next test sees.
- ``cli_run(*args)``: ``kaplan-fcr run ARGS --out DIR --json FILE`` through ``cli.main``,
  once per distinct ``args``; returns ``(bag, online result dict)``. The bag is shared: tests
  read it (score, export-csv, load_bag) and write what they make elsewhere. The result dict is
  a fresh copy per call.

Test-only environment (nothing here changes what a user runs):

- ``KFR_TEST_DOMAIN_BASE``: base of the ROS domain ids of the ROS tests (test_ros_graph.py,
  domain()); give every parallel session its own base (the workers of one parallel run share
  one, below).
- ``KFR_CLAIM_WAIT_S`` (the launcher's documented setting, ros/launcher.claim_wait_default):
  how long a test's launch listens for another graph in its namespace before it claims it
  (0.3 s here; 2 s by default for users). Every test launch has a domain id and namespace of
  its own, so nothing else can be there and the listening is pure waiting. In-process
  launches pass ``claim_wait_s=claim_wait()`` (the launcher's own option); CLI subprocesses
  get ``claim_env()`` in their environment, which the launcher reads at import. Tests of the
  refusal itself (test_ros_graph: a second graph in a namespace) use neither and keep
  the full wait. Not set in ``os.environ``: a test opts in.
"""

import copy
import json
import os
import signal

import pytest

# A session started in the background of a non-interactive shell (`cmd &`, nohup, some CI
# runners) inherits SIGINT ignored, and so would every process the tests start: the tests
# that interrupt a run with SIGINT like Ctrl-C (test_readme's bounded lines, test_cli_exit)
# would then see it run on to the end. Restore the default, as an interactive shell has it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

#: The highest offset a test file adds to the base (test_ros_graph.py lists the blocks).
MAX_DOMAIN_OFFSET = 83
#: Every domain id the suite uses stays within 1-101. A participant of domain d listens on
#: UDP ports 7400 + 250 d + 10 ... (+ 2 per participant); for d from 102 to 214 they fall in
#: Linux's ephemeral range (32768-60999), where any process's outgoing socket may already hold
#: one (ROS 2's "About Domain ID" page gives 0-101 as the safe choice for this reason). The
#: suite used 100-232 until a run of 20 rounds of two graphs at once failed in round 8: an
#: evaluator and the injector of one graph never discovered each other within 30 s.
#: Bases 1 to 18 keep base + offset <= 101; domain 0, every ROS user's default, is left alone.
LOWEST_DOMAIN = 1
DOMAIN_BASES = 101 - MAX_DOMAIN_OFFSET - LOWEST_DOMAIN + 1


def domain_base():
    """The base of this session's ROS domain ids: ``KFR_TEST_DOMAIN_BASE``, else one from
    the process id (a session of its own, away from another on this machine)."""
    base = int(os.environ.get('KFR_TEST_DOMAIN_BASE',
                              LOWEST_DOMAIN + os.getpid() % DOMAIN_BASES))
    if not LOWEST_DOMAIN <= base < LOWEST_DOMAIN + DOMAIN_BASES:
        raise pytest.UsageError(
            f'KFR_TEST_DOMAIN_BASE {base}: expected {LOWEST_DOMAIN} to '
            f'{LOWEST_DOMAIN + DOMAIN_BASES - 1} (the suite adds up to {MAX_DOMAIN_OFFSET} and '
            'keeps its domain ids within 1-101)')
    return base


# Run in parallel (pytest-xdist, `make test`): every worker takes the same base of ROS domain
# ids, so that the files' blocks of ids (test_ros_graph.domain) stay apart whichever worker
# runs a file; a fixed KFR_TEST_DOMAIN_BASE still wins.
if os.environ.get('PYTEST_XDIST_TESTRUNUID') and not os.environ.get('KFR_TEST_DOMAIN_BASE'):
    os.environ['KFR_TEST_DOMAIN_BASE'] = str(
        LOWEST_DOMAIN + int(os.environ['PYTEST_XDIST_TESTRUNUID'][:8], 16) % DOMAIN_BASES)


def pytest_collection_modifyitems(config, items):
    """Every test file is an xdist group of its own (``--dist loadgroup``): its module
    fixtures are made once. With two workers two files that run ROS graphs (the README's
    examples launch some too) run at once, each on its own block of domain ids and namespaces.
    The graph files ran one after another for a while: beside test_ros_bags, an external
    governor of test_ros_governors once heard no frequency for 1.1 s after the first tick (its
    reader not yet matched from its side) and the run ended by --governor-timeout. The
    injector now starts only when its peers have matched from their side too
    (ros/injector.StartGate.unmatched)."""
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group(name))


#: Listening time of a test launch before it claims its namespace (see the docstring).
CLAIM_WAIT_S = float(os.environ.get('KFR_CLAIM_WAIT_S', '0.3'))


def claim_wait():
    """``claim_wait_s`` for a test's ``launch()``: no other graph shares its domain."""
    return CLAIM_WAIT_S


def claim_env():
    """The environment entry that gives a launching subprocess the same short claim wait."""
    return {'KFR_CLAIM_WAIT_S': str(CLAIM_WAIT_S)}



def message_counts(bag_dir):
    """Messages per topic of a bag as rosbags' AnyReader (every message deserialized) and the
    mcap library's ROS 2 decoder count them: ``(by_rosbags, by_mcap)``, topics with any."""
    from pathlib import Path

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([Path(bag_dir)], default_typestore=get_typestore(Stores.ROS2_KILTED)) \
            as reader:
        by_rosbags = {}
        for conn, _stamp, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            by_rosbags[conn.topic] = by_rosbags.get(conn.topic, 0) + 1
    (mcap_file,) = Path(bag_dir).glob('*.mcap')
    by_mcap = {}
    with open(mcap_file, 'rb') as fh:
        for _s, channel, _m, _d in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            by_mcap[channel.topic] = by_mcap.get(channel.topic, 0) + 1
    return by_rosbags, by_mcap


def metadata_counts(bag_dir):
    """From a bag's metadata.yaml: ``(messages per topic with any, duration ns, total)``."""
    from pathlib import Path

    import yaml
    info = yaml.safe_load((Path(bag_dir) / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count'] if t['message_count']}
    return counts, info['duration']['nanoseconds'], info['message_count']


def reuse_first_result(monkeypatch, module, name):
    """Patch ``module.name`` so that every call after the first returns the first call's
    result (for a test whose second call must see the same numbers, not recompute them).
    Returns the list of results computed (one once it was called)."""
    ran = []
    original = getattr(module, name)

    def once(*args, **kwargs):
        if not ran:
            ran.append(original(*args, **kwargs))
        return ran[0]
    monkeypatch.setattr(module, name, once)
    return ran

@pytest.fixture(scope='session')
def _sine10_shared():
    from kaplan_fcr_ros.sim import make_request, simulate
    return simulate(make_request('fcr-n-sine:10', 0.75, 0.04), progress=False)[0]


@pytest.fixture
def sine10_run(_sine10_shared):
    """The in-process fcr-n-sine:10 run at Y0 = 0.75, 4 % droop: 20 000 ticks, a pass."""
    return copy.deepcopy(_sine10_shared)


@pytest.fixture(scope='session')
def cli_run(tmp_path_factory):
    """``cli_run(*args)``: ``(bag, online result)`` of ``kaplan-fcr run ARGS``, run once."""
    from kaplan_fcr_ros.cli import main
    done = {}

    def run(*args):
        if args not in done:
            tmp = tmp_path_factory.mktemp('cli_run')
            out, js = tmp / 'runs', tmp / 'run.json'
            assert main(['run', *args, '--out', str(out), '--json', str(js)]) == 0, args
            (bag,) = [p for p in out.iterdir() if p.is_dir()]
            done[args] = bag, js.read_text()
        bag, text = done[args]
        return bag, json.loads(text)[0]
    return run
