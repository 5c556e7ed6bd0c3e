"""
A minimal client of the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the
foxglove-sdk server's; the message formats of the protocol's v1 specification): JSON text
frames ``serverInfo`` and ``advertise`` from the server, ``subscribe`` from the client, and
binary ``MessageData`` frames (opcode 1, uint32 subscription id, uint64 log time, payload).
For test_live.py and bench/bench_live.py.
"""

import json
import struct
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 1


class FoxgloveClient:
    def __init__(self, url, timeout_s=60.0, max_queue=16):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5,
                                  max_size=None, max_queue=max_queue)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.02)
        self.channels = {}  # topic -> advertised channel (dict)
        self.by_sub = {}  # subscription id -> topic
        self.received = {}  # topic -> [(log time, payload)]
        self._next = 1

    def wait_for(self, topics, timeout_s=60.0):
        """Read until every one of ``topics`` is advertised."""
        deadline = time.monotonic() + timeout_s
        while not set(topics) <= set(self.channels):
            self._handle(self.ws.recv(timeout=max(0.01, deadline - time.monotonic())))

    def subscribe(self, *topics):
        subs = []
        for topic in topics:
            sid, self._next = self._next, self._next + 1
            self.by_sub[sid] = topic
            self.received.setdefault(topic, [])
            subs.append({'id': sid, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def _handle(self, frame):
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get('op') == 'advertise':
                for channel in msg['channels']:
                    self.channels[channel['topic']] = channel
        elif frame[0] == MESSAGE_DATA:
            sid, stamp = struct.unpack_from('<IQ', frame, 1)
            self.received[self.by_sub[sid]].append((stamp, bytes(frame[13:])))

    def read(self, until=None, timeout_s=600.0):
        """Read frames until the server closes (or ``until()`` is true, or the timeout)."""
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline and not (until and until()):
                try:
                    self._handle(self.ws.recv(timeout=1.0))
                except TimeoutError:
                    continue
        except ConnectionClosed:
            pass

    def close(self):
        self.ws.close()


def idle_client(url, topics, timeout_s=60.0):
    """A client that subscribes to ``topics`` (and every other advertised one) and then never
    reads: its receive queue holds one frame, so once it is full the connection stops
    reading from the socket and the server's sends back up (the attack of issue 27)."""
    client = FoxgloveClient(url, timeout_s, max_queue=1)
    client.wait_for(topics, timeout_s)
    client.subscribe(*client.channels)
    return client
