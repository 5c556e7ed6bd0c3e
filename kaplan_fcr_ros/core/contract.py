"""
The governor contract's rules, in one place for ``launch`` (the injector) and
``check-governor`` (pure: no rclpy). docs/governor.md states them for users.

Stepped mode needs a per-message governor: exactly one setpoint for each frequency message,
sent after that message arrived. :class:`OneForOne` follows the count: a setpoint when every
frequency message sent is answered already (before the first one, or a second answer to
one) breaks it, as does a setpoint that is not a finite number. An own-clock governor (one
that publishes on its own timer) answers one-for-one by chance when the lockstep is faster
than its timer, so both sides also pause before the ticks in ``PROBE_TICKS`` (all inside the
first second of the run) for ``PROBE_S`` with every message answered: a governor on its own
clock publishes in that pause and is refused there, a per-message one never does.
"""

import math

#: The ticks before which the stepped lockstep pauses (every frequency message answered).
PROBE_TICKS = (1, 10, 50)
#: How long each pause lasts (s of wall time): longer than the period of a 10 Hz timer.
PROBE_S = 0.1
#: The real-time mode's default limit on a governor's silence (s), ``--governor-timeout``.
GOVERNOR_TIMEOUT_S = 1.0

RUN_OWN_CLOCK = ('stepped mode needs exactly one setpoint per frequency message, sent after '
                 'that message; a governor on its own clock runs with --mode realtime '
                 '(docs/governor.md)')


class ContractBroken(Exception):
    """A governor broke the contract; the message names it and what it did."""


class OneForOne:
    """
    Stepped-mode bookkeeping: ``frequency()`` for each message sent, ``setpoint(value)`` for
    each setpoint received; ``setpoint`` raises :class:`ContractBroken` on an extra or a
    non-finite setpoint.
    """

    def __init__(self, governor='the governor', topic='governor/gv_setpoint'):
        self.governor = governor
        self.topic = topic
        self.sent = 0
        self.answers = 0

    def frequency(self):
        self.sent += 1

    def setpoint(self, value, pausing=False):
        self.answers += 1
        if self.answers > self.sent:
            if self.sent == 0:
                when = 'before the first frequency message'
            elif pausing:
                when = (f'while the bench paused {PROBE_S:g} s with all {self.sent} frequency '
                        'message(s) answered (a governor on its own clock)')
            else:
                when = (f'a second answer to frequency message {self.sent - 1} '
                        '(two setpoints for one message)')
            raise ContractBroken(
                f'{self.governor} published setpoint {self.answers} on {self.topic} for '
                f'{self.sent} frequency message(s): {when}; {RUN_OWN_CLOCK}')
        check_finite(value, self.governor, self.topic, self.answers - 1)

    @staticmethod
    def pause_before(tick):
        """Seconds to hold frequency message ``tick`` back (0: send it at once)."""
        return PROBE_S if tick in PROBE_TICKS else 0.0


def check_finite(value, governor, topic, tick):
    """A setpoint must be a finite number (either mode)."""
    if not math.isfinite(value):
        raise ContractBroken(f'{governor} published a setpoint that is NaN or inf '
                             f'({value!r}) on {topic} at tick {tick} (t = {tick * 0.01:.2f} s): '
                             'a setpoint must be finite, 0 to 1 pu')


def qos_problems(publishers, subscribers, setpoint_topic, frequency_topic):
    """
    Incompatible QoS of the governor's endpoints, as messages. ``publishers``: the
    ``governor/gv_setpoint`` writers, ``subscribers``: the ``fcr/frequency`` readers, each a
    dict ``node``, ``reliability`` and ``durability`` (lower-case policy names). The bench
    reads setpoints reliably and publishes frequency volatile: a best-effort writer or a
    transient-local reader never matches it (DDS says so only in the node's log).
    """
    problems = []
    for p in publishers:
        if p.get('reliability') == 'best_effort':
            problems.append(f'{p["node"]} offers {setpoint_topic} with best-effort '
                            'reliability; the bench subscribes reliable (incompatible QoS: '
                            'RELIABILITY): publish it reliable')
    for s in subscribers:
        if s.get('durability') == 'transient_local':
            problems.append(f'{s["node"]} subscribes {frequency_topic} transient local; the '
                            'bench publishes it volatile (incompatible QoS: DURABILITY): '
                            'subscribe it volatile')
    return problems


__all__ = ['OneForOne', 'ContractBroken', 'check_finite', 'qos_problems', 'PROBE_TICKS',
           'PROBE_S', 'GOVERNOR_TIMEOUT_S']
