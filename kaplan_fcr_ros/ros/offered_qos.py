"""
The QoS a topic's publishers offer, as the graph reports it, in rosbag2's form (bag format
version 9: ``offered_qos_profiles``, one profile per publisher), for the recorder's bag.

DDS discovery carries reliability, durability, deadline, lifespan and liveliness but not the
history: rmw reports it as ``unknown`` with depth 0, and so do rosbag2's own bags.
"""

_INFINITE_NS = (1 << 63) - 1


def _duration(value):
    ns = int(getattr(value, 'nanoseconds', value))
    ns = min(max(ns, 0), _INFINITE_NS)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def _policy(value):
    name = getattr(value, 'name', str(value)).lower()
    return 'unknown' if name.endswith('unknown') else name


def qos_as_rosbag2(qos):
    """A QoSProfile (rclpy) as a rosbag2 v9 profile dict (``topics.qos_profile``'s keys)."""
    return {
        'history': _policy(qos.history),
        'depth': int(qos.depth),
        'reliability': _policy(qos.reliability),
        'durability': _policy(qos.durability),
        'deadline': _duration(qos.deadline),
        'lifespan': _duration(qos.lifespan),
        'liveliness': _policy(qos.liveliness),
        'liveliness_lease_duration': _duration(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def offered_profiles(node, topic_name):
    """The profiles the publishers of ``topic_name`` offer (the graph as ``node`` sees it),
    ordered by publisher node; ``[]`` when none is known."""
    infos = sorted(node.get_publishers_info_by_topic(topic_name),
                   key=lambda i: (i.node_namespace, i.node_name))
    return [qos_as_rosbag2(info.qos_profile) for info in infos]


__all__ = ['offered_profiles', 'qos_as_rosbag2']
