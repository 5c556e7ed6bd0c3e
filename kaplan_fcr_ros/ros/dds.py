"""
Where the graph's DDS sockets listen: loopback only unless the user opens an interface.

``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` limits whom a participant discovers, not where it
binds: rmw_fastrtps then adds a UDP transport of its own that binds ``0.0.0.0`` and every
interface. The launcher therefore hands every node (both layouts, and its own participant) a
Fast DDS XML profile whose only transport is UDPv4 restricted to 127.0.0.1, with discovery by
unicast to 127.0.0.1 (no multicast), and sets the discovery range to ``SUBNET`` so that
rmw_fastrtps leaves the profile's transports alone (the profile itself keeps discovery on this
machine).

No shared-memory transport: Fast DDS's, when a participant reopens the port of a process that
ended (participant ids, and so ports, are reused run after run in a domain), may leave a peer
writing into the segment it replaced, and that peer's data never arrives although both sides
show the match (eProsima/Fast-DDS issues #5053 and #2811, pull request #4728). Twenty rounds of
two multi-process graphs at once lost one run that way in round 8 (the evaluator received
nothing from the injector, not even its latched run/metadata: no verdict); without the
transport, 20 of 20. What UDP on loopback costs is within this machine's noise
(bench/bench_graph.py, stepped multi layout: 5.6x and 6.7x real time with it, 4.5x to 6.2x
without).

``interface``: ``None`` / ``'loopback'`` (the default), an IPv4 address of this machine (that
interface and loopback, discovery by multicast on them: for a governor on another machine), or
``'all'`` (no profile: DDS as the user's environment configures it).

Pure Python, no rclpy.
"""

import hashlib
import ipaddress
import os
import socket
import tempfile
from pathlib import Path

from ..errors import InputError

PROFILE_ENV = ('FASTDDS_DEFAULT_PROFILES_FILE', 'FASTRTPS_DEFAULT_PROFILES_FILE')
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: Participants per domain that unicast discovery on loopback reaches (Fast DDS default: 4).
MAX_PARTICIPANTS = 32

_LOCATOR = '<locator><udpv4><address>{}</address></udpv4></locator>'
#: Reliable writers' heartbeat period (ns; Fast DDS default 3 s). A writer learns that its
#: samples arrived only from the ACKNACK a heartbeat asks for, so a node that waits for its
#: last messages to be acknowledged before it exits (ros/common.flush_publishers) waited up to
#: 3 s: the multi layout's end of a run took 2 s longer than its last tick needed.
HEARTBEAT_NS = 100_000_000


def check_interface(interface):
    """Normalise ``--network-interface``: 'loopback', 'all' or an IPv4 address string."""
    if interface in (None, '', 'loopback', 'lo', '127.0.0.1'):
        return 'loopback'
    if interface == 'all':
        return 'all'
    try:
        address = ipaddress.IPv4Address(str(interface))
    except ValueError:
        raise InputError(f'--network-interface {interface!r}: expected an IPv4 address of this '
                         'machine, "loopback" (the default) or "all"') from None
    if address.is_unspecified or address.is_multicast:
        raise InputError(f'--network-interface {interface}: expected the address of one '
                         'interface (use "all" for every interface)')
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((str(address), 0))
    except OSError:
        raise InputError(f'--network-interface {interface}: not an address of this machine '
                         '(see `ip -4 addr`)') from None
    return str(address)


def profile_xml(interface='loopback'):
    """The Fast DDS XML profile for ``interface`` ('loopback' or an IPv4 address)."""
    interface = check_interface(interface)
    if interface == 'all':
        raise ValueError('no profile for "all": the environment configures DDS')
    addresses = ['127.0.0.1'] + ([interface] if interface != 'loopback' else [])
    allow = '\n'.join(f'          <address>{a}</address>' for a in addresses)
    # Discovery is per pair of participants; a node that starts after another's first
    # announcements learns of it at its next one: announce for 2 s at start, then every
    # second (Fast DDS: 5 x 0.1 s, then every 3 s), so sibling nodes meet within a second.
    discovery = (
        '          <discovery_config>\n'
        '            <leaseDuration><sec>10</sec></leaseDuration>\n'
        '            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>\n'
        '            <initialAnnouncements>\n'
        '              <count>20</count>\n'
        '              <period><nanosec>100000000</nanosec></period>\n'
        '            </initialAnnouncements>\n'
        '          </discovery_config>\n')
    if interface == 'loopback':
        builtin = (
            '        <builtin>\n'
            + discovery +
            '          <metatrafficUnicastLocatorList>\n'
            f'            {_LOCATOR.format("127.0.0.1")}\n'
            '          </metatrafficUnicastLocatorList>\n'
            '          <initialPeersList>\n'
            f'            {_LOCATOR.format("127.0.0.1")}\n'
            '          </initialPeersList>\n'
            '        </builtin>\n')
        name = 'loopback'
    else:
        builtin = '        <builtin>\n' + discovery + '        </builtin>\n'  # multicast
        name = 'interface_' + interface.replace('.', '_')
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<!-- kaplan_fcr_ros: DDS sockets on {" and ".join(addresses)} only (generated by the launcher;
     see kaplan_fcr_ros/ros/dds.py). Use with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>kfr_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
{allow}
        </interfaceWhiteList>
        <maxInitialPeersRange>{MAX_PARTICIPANTS}</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="kfr_{name}" is_default_profile="true">
      <rtps>
{builtin}        <userTransports>
          <transport_id>kfr_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="kfr_writer" is_default_profile="true">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>{HEARTBEAT_NS}</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
'''


def profile_file(interface='loopback', directory=None):
    """Write the profile for ``interface`` (once; content-addressed) and return its path."""
    text = profile_xml(interface)
    directory = Path(directory or Path(tempfile.gettempdir()) /
                     f'kaplan_fcr_ros_{os.getuid()}')
    directory.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = directory / f'fastdds_{digest}.xml'
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def dds_environment(interface='loopback', environ=None):
    """
    The environment variables to set for ``interface`` (a dict; ``None`` values mean unset).
    ``'all'`` changes nothing but the discovery range, which defaults to ``SUBNET`` there.
    """
    interface = check_interface(interface)
    environ = os.environ if environ is None else environ
    if interface == 'all':
        return {RANGE_ENV: environ.get(RANGE_ENV) or 'SUBNET'}
    path = str(profile_file(interface))
    # FASTRTPS_DEFAULT_PROFILES_FILE is the old name (rmw_fastrtps warns about it): unset, so
    # that a user's old setting cannot replace the profile.
    return {PROFILE_ENV[0]: path, PROFILE_ENV[1]: None, RANGE_ENV: 'SUBNET'}


class environment:
    """Context manager: apply ``dds_environment(interface)`` to ``os.environ``, then restore."""

    def __init__(self, interface='loopback'):
        self.updates = dds_environment(interface)
        self.saved = {}

    def __enter__(self):
        for key, value in self.updates.items():
            self.saved[key] = os.environ.get(key)
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        return self.updates

    def __exit__(self, *exc):
        for key, value in self.saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        return False


__all__ = ['check_interface', 'profile_xml', 'profile_file', 'dds_environment', 'environment']
