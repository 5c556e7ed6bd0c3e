"""
A run owns its namespace on its domain.

The launcher claims the namespace before it starts any node: its own node joins the graph,
waits long enough for discovery, and refuses the run when anything is already there (a node
in the namespace, a publisher on one of the run's topics, another launcher's ``run/claim``);
only then does it publish its own claim (latched: run id, pid, host, bag). During the run the
injector checks the graph twice a second: a second node of one of our names, a foreign
publisher on one of the run's topics, or another run's claim fails the run, naming them.
So two runs in one namespace are never mixed into one bag.
"""

import json
import os
import socket
import time

from std_msgs.msg import String

from ..topics import (ALL_TOPICS, CONTROL_TOPICS, EVALUATOR, GOVERNOR, INJECTOR,
                      LAUNCHER_PREFIX, PLANT, PUBLISHER_OF, RECORDER, RUN_CLAIM, absolute)
from .common import LATCHED

OUR_NODES = (INJECTOR, GOVERNOR, PLANT, EVALUATOR, RECORDER)
UNKNOWN = '_NODE_NAME_UNKNOWN_'  # rmw's name for a node it has not been told about yet
NOT_NAMED = 'a node not named yet'
RUN_TOPICS = ALL_TOPICS + CONTROL_TOPICS


def _namespace(ns):
    return '/' + ns.strip('/') if ns.strip('/') else '/'


def _full(name, namespace):
    namespace = _namespace(namespace)
    return f'{namespace.rstrip("/")}/{name}'


def nodes_in(node, namespace):
    """Fully qualified names of the (visible) nodes in ``namespace``, duplicates kept."""
    namespace = _namespace(namespace)
    return [_full(name, ns) for name, ns in node.get_node_names_and_namespaces()
            if ns == namespace and not name.startswith('_')]


def publishers_of(node, topic, namespace):
    """``[(node full name, topic full name)]`` of every publisher of ``topic``."""
    full = absolute(topic.name, namespace.strip('/'))
    return [(_full(info.node_name, info.node_namespace), full)
            for info in node.get_publishers_info_by_topic(full)]


def foreign_publishers(node, namespace, governor='builtin'):
    """
    Problems with the publishers of the run's topics: more than one publisher, or one that
    is not the node that owns the topic (``governor='external'``: any one node may be the
    governor; ``''``: unknown, the same).
    """
    problems = []
    for topic in RUN_TOPICS:
        owner = PUBLISHER_OF[topic]
        pubs = publishers_of(node, topic, namespace)
        # A writer discovered before its node's name (ros_discovery_info) is not known yet:
        # one such publisher is not a second one.
        names = [n.rsplit('/', 1)[-1] for n, _ in pubs if UNKNOWN not in n]
        if owner == GOVERNOR and governor != 'builtin':
            ok = len(pubs) <= 1
        elif owner == LAUNCHER_PREFIX:
            ok = len(pubs) <= 1 and all(n.startswith(LAUNCHER_PREFIX) for n in names)
        else:
            ok = len(pubs) <= 1 and all(n == owner for n in names)
        if not ok:
            full = absolute(topic.name, namespace.strip('/'))
            problems.append(f'{len(pubs)} publishers on {full} (expected only {owner}): '
                            + ', '.join(n for n, _ in pubs))
    return problems


def duplicate_nodes(node, namespace):
    """Our node names that appear more than once in ``namespace`` (a second graph)."""
    seen = nodes_in(node, namespace)
    return sorted({n for n in seen if seen.count(n) > 1 and n.rsplit('/', 1)[-1] in OUR_NODES})


def _ours(name):
    return name in OUR_NODES and name != GOVERNOR or name.startswith(LAUNCHER_PREFIX)


def describe_claim(claim):
    return (f'run {claim.get("run_id", "?")} (pid {claim.get("pid", "?")} on '
            f'{claim.get("host", "?")}, test {claim.get("test", "?")}, bag '
            f'{claim.get("bag", "?")})')


class ClaimListener:
    """Collects the ``run/claim`` of every other run (latched: late joiners get it)."""

    def __init__(self, node, run_id):
        self.run_id = run_id
        self.others = {}
        node.create_subscription(String, RUN_CLAIM.name, self._on_claim, LATCHED)

    def _on_claim(self, msg):
        try:
            claim = json.loads(msg.data)
        except ValueError:
            claim = {'run_id': f'unreadable claim {msg.data[:40]!r}'}
        if not isinstance(claim, dict):
            claim = {'run_id': f'unreadable claim {msg.data[:40]!r}'}
        if claim.get('run_id') != self.run_id:
            self.others[str(claim.get('run_id'))] = claim

    def problems(self):
        return [f'another run claims it: {describe_claim(c)}' for c in self.others.values()]


class NamespaceClaim:
    """
    The launcher's claim: ``check(wait_s)`` spins ``executor`` while discovery runs and
    returns the reasons the namespace is not free (empty: free; then ``publish()``).
    """

    def __init__(self, node, executor, namespace, domain_id, run_id, info, governor='builtin'):
        self.node = node
        self.governor = governor
        self.executor = executor
        self.namespace = namespace
        self.domain_id = domain_id
        self.claim = dict(info, run_id=run_id, pid=os.getpid(), host=socket.gethostname(),
                          started=time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()))
        self.listener = ClaimListener(node, run_id)
        self.publisher = None

    def conflicts(self):
        me = _full(self.node.get_name(), self.node.get_namespace())
        problems = self.listener.problems()
        others = [n for n in nodes_in(self.node, self.namespace) if n != me]
        if self.governor == 'external':  # the user's governor is expected there: only ours
            others = [n for n in others if _ours(n.rsplit('/', 1)[-1])]
        if others:
            problems.append('nodes already there: ' + ', '.join(sorted(others)))
        for topic in RUN_TOPICS:
            pubs = publishers_of(self.node, topic, self.namespace)
            names = sorted({n for n, _ in pubs})
            if self.governor == 'external' and PUBLISHER_OF[topic] == GOVERNOR and \
                    len(pubs) <= 1 and not any(_ours(n.rsplit('/', 1)[-1]) for n in names):
                continue
            if pubs:
                known = [n for n in names if UNKNOWN not in n] or [NOT_NAMED]
                problems.append(f'{pubs[0][1]} already published by ' + ', '.join(known))
        return problems

    def check(self, wait_s, naming_s=1.5, work=None):
        """Listen up to ``wait_s``; on a conflict, up to ``naming_s`` more to learn names.
        ``work()``, if given, runs after a first look that found no conflict: discovery goes
        on meanwhile (in the middleware's threads), so the wait is not made longer by it
        unless it takes longer."""
        deadline = time.monotonic() + wait_s
        while True:
            self.executor.spin_once(timeout_sec=0.05)
            problems = self.conflicts()
            if work is not None and not problems:
                work, pending = None, work
                pending()
                problems = self.conflicts()
            if problems or time.monotonic() >= deadline:
                break
        named = time.monotonic() + naming_s
        while problems and time.monotonic() < named and (
                not self.listener.others or any(NOT_NAMED in p for p in problems)):
            self.executor.spin_once(timeout_sec=0.05)
            problems = self.conflicts() or problems
        return problems

    def refusal(self, problems):
        domain = self.domain_id if self.domain_id is not None else \
            os.environ.get('ROS_DOMAIN_ID', '0')
        return (f'namespace {_namespace(self.namespace)} on ROS domain {domain} is in use, '
                'the run was not started (nothing recorded): ' + '; '.join(problems)
                + '. Give this run its own --namespace or --domain-id.')

    def publish(self):
        self.publisher = self.node.create_publisher(String, RUN_CLAIM.name, LATCHED)
        self.publisher.publish(String(data=json.dumps(self.claim)))


__all__ = ['NamespaceClaim', 'ClaimListener', 'foreign_publishers', 'duplicate_nodes',
           'nodes_in', 'OUR_NODES']
