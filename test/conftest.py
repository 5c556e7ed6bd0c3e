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
  domain()); give every parallel session its own base.
- ``KFR_TEST_CLAIM_WAIT_S``: how long a test's launch listens for another graph in its
  namespace before it claims it (0.3 s here; 2 s, ``ros/launcher.CLAIM_WAIT_S``, for users).
  Every test launch has a domain id and namespace of its own, so nothing else can be there
  and the listening is pure waiting. In-process launches pass ``claim_wait_s=claim_wait()``
  (the launcher's own option); CLI subprocesses get ``claim_env()`` in their environment,
  which the launcher reads at import (only this variable name, meant for the suite). Tests
  of the refusal itself (test_ros_graph: a second graph in a namespace) use neither and keep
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

#: Listening time of a test launch before it claims its namespace (see the docstring).
CLAIM_WAIT_S = float(os.environ.get('KFR_TEST_CLAIM_WAIT_S', '0.3'))


def claim_wait():
    """``claim_wait_s`` for a test's ``launch()``: no other graph shares its domain."""
    return CLAIM_WAIT_S


def claim_env():
    """The environment entry that gives a launching subprocess the same short claim wait."""
    return {'KFR_TEST_CLAIM_WAIT_S': str(CLAIM_WAIT_S)}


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
