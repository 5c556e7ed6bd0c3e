"""
Bags that carry themselves (issue 17): the rosbag2 Metadata record inside the MCAP file, the
publishers' own QoS in ``offered_qos_profiles``, and every bag passing the checks of
mcap_doctor.py (the mcap library's parsers and CRC checks, the summary against the data).

The rosbag2 record is what rosbag2's MCAP storage plugin writes (rosbag2_storage_mcap,
``MCAPStorage::update_metadata``): a Metadata record named ``rosbag2`` whose
``serialized_metadata`` is the bag's metadata as YAML, the part of metadata.yaml under
``rosbag2_bagfile_information``.

ROS domain ids: ``KFR_TEST_DOMAIN_BASE`` + 73 (test_ros_graph's scheme).
"""

import shutil

import pytest
import yaml

from conftest import claim_wait, domain_base
from mcap_doctor import check_mcap

from kaplan_fcr_ros.bag.recover import recover_bag
from kaplan_fcr_ros.resources import shipped_file
from kaplan_fcr_ros.sim import make_request
from kaplan_fcr_ros.topics import ALL_TOPICS, POWER, absolute, qos_profile

BASE_DOMAIN = domain_base()


def _mcap(bag):
    (path,) = bag.glob('*.mcap')
    return path


def _metadata_yaml(bag):
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _carries_itself(bag):
    """The doctor's findings, with the rosbag2 record equal to metadata.yaml."""
    found = check_mcap(_mcap(bag))
    assert set(found['metadata']) == {'rosbag2'}
    record = found['metadata']['rosbag2']
    assert set(record) == {'serialized_metadata'}
    inner = yaml.safe_load(record['serialized_metadata'])
    assert inner == _metadata_yaml(bag)
    assert inner['version'] == 9 and inner['storage_identifier'] == 'mcap'
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in inner['topics_with_message_count'] if t['message_count']}
    assert counts == dict(found['messages'])
    return found, inner


def test_in_process_bag(cli_run):
    bag, _result = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')
    found, inner = _carries_itself(bag)
    # 20 000 ticks of a sine run (conftest: sine10_run), on /clock and 9 signal topics.
    assert found['messages']['/plant/power'] == found['messages']['/clock'] == 20000
    # In-process: the profiles the nodes publish with, one per topic (topics.qos_profile).
    for topic in ALL_TOPICS:
        name = absolute(topic.name)
        if name in found['channels']:
            offered = yaml.safe_load(found['channels'][name].metadata['offered_qos_profiles'])
            assert offered == [qos_profile(topic)], name
    by_name = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in inner['topics_with_message_count']}
    assert by_name['/plant/power'] == [qos_profile(POWER)]


def test_shipped_bag():
    found, inner = _carries_itself(shipped_file('bags/grid_frequency_1h'))
    # bags/README.md: one hour at 10 Hz, plus run/metadata.
    assert dict(found['messages']) == {'/fcr/frequency': 36000, '/run/metadata': 1}
    assert inner['duration']['nanoseconds'] == 3599_900_000_000


def test_recovered_bag_carries_its_new_content(cli_run, tmp_path):
    source, _ = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')
    bag = tmp_path / source.name
    shutil.copytree(source, bag)
    path = _mcap(bag)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) * 2 // 3])  # a crash inside a write: no summary
    report = recover_bag(bag)
    assert report.repaired == [path.name]
    found, inner = _carries_itself(bag)
    kept = report.kept[path.name]
    assert 0 < kept < 200_002 and inner['message_count'] == kept


@pytest.fixture(scope='module')
def graph_bag(tmp_path_factory):
    from kaplan_fcr_ros.ros.launcher import launch
    out = tmp_path_factory.mktemp('graph')
    result = launch(make_request('fcr-n-step', 0.6, 0.04, stop_s=3.0), namespace='sd_graph',
                    domain_id=BASE_DOMAIN + 73, out=out, progress=False,
                    claim_wait_s=claim_wait())
    assert result.status['state'] == 'done', result.message
    return result.bag


def test_graph_bag(graph_bag):
    found, inner = _carries_itself(graph_bag)
    # --stop 3: 300 ticks on every per-tick topic (the recorder's own report agrees).
    assert found['messages']['/sd_graph/plant/power'] == 300
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    for topic in ALL_TOPICS:
        name = absolute(topic.name, 'sd_graph')
        offered = yaml.safe_load(found['channels'][name].metadata['offered_qos_profiles'])
        if not found['messages'].get(name):
            # Nothing published on it in this run (the real-time timing records, plant/timing
            # and fcr/tick_times, in a stepped run): no publisher was asked of the graph; the
            # bag keeps the profile the topic is declared with (topics.qos_profile).
            assert [(p['reliability'], p['durability']) for p in offered] == [
                ('reliable', 'transient_local' if topic.latched else 'volatile')], name
            continue
        # One publisher per topic (topics.PUBLISHER_OF), as DDS discovery reports it: the
        # history is not part of discovery (rmw: unknown, depth 0, as in rosbag2's own
        # bags); reliability and durability are the publisher's (topics.qos_profile);
        # deadline, lifespan and lease unset (rmw's infinite duration).
        assert offered == [{
            'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
            'durability': 'transient_local' if topic.latched else 'volatile',
            'deadline': infinite, 'lifespan': infinite, 'liveliness': 'automatic',
            'liveliness_lease_duration': infinite,
            'avoid_ros_namespace_conventions': False}], name
    listed = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
              for t in inner['topics_with_message_count']}
    assert listed['/sd_graph/plant/power'][0]['durability'] == 'volatile'
    assert listed['/sd_graph/evaluator/results'][0]['durability'] == 'transient_local'


def test_offered_qos_asked_late_and_a_graph_that_is_gone(tmp_path):
    """The recorder's channels take their QoS when the first message is written (or at
    close); when the graph cannot answer any more (its context shut down), the bag still
    closes whole, with the profile the topic declares."""
    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.bag.writer import BagWriter
    from kaplan_fcr_ros.topics import FLOW
    asked = []
    offered = [{'history': 'unknown', 'depth': 0, 'reliability': 'best_effort'}]

    def graph():
        asked.append('power')
        return offered

    def gone():
        raise RuntimeError('context is not valid')
    bag = tmp_path / 'late'
    with BagWriter(bag) as writer:
        writer.add_topic('/plant/power', POWER.msgtype, qos_profile(POWER), offered=graph)
        writer.add_topic('/plant/flow', FLOW.msgtype, qos_profile(FLOW), offered=gone)
        assert asked == []  # nothing asked before a message
        writer.write('/plant/power', 0, cdr.encode_float64(1.0))
        assert asked == ['power']
    found, inner = _carries_itself(bag)
    by_name = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in inner['topics_with_message_count']}
    assert by_name == {'/plant/power': offered, '/plant/flow': [qos_profile(FLOW)]}
    assert yaml.safe_load(found['channels']['/plant/flow'].metadata['offered_qos_profiles']) \
        == [qos_profile(FLOW)]
