"""
In-process recorder tests: record synthetic 1 kHz publishers, read the bag back twice.

Each bag is read with ``rosbags``' reader and independently with ``mcap`` + ``mcap-ros2-support``
(MCAP) or plain ``sqlite3`` + ``rclpy.serialization`` (sqlite3): the counts must equal what the
publishers sent, the types and type hashes what they announced, and every decoded value the
synthetic reference ``expected_joint_state(k)`` / ``expected_time_reference(k)``.
"""

import sqlite3

from ceva_ros.recording.baginfo import bag_info_text, read_metadata
from ceva_ros.recording.bagio import BagError, BagWriter, typestore
from ceva_ros.recording.msgconv import msg_to_dict
from ceva_ros.recording.recorder import Recorder
from ceva_ros.recording.synthetic import (
    expected_joint_state, expected_time_reference, SyntheticPublishers)
import pytest
from rosbags.rosbag2 import Reader
import yaml

N = 400  # messages per topic (0.4 s at 1 kHz)
JOINT = '/rec/valve/state'
EVENTS = '/rec/events'
OTHER = '/rec/other/state'


def _reference(topic, k):
    return expected_time_reference(k) if topic == EVENTS else expected_joint_state(k)


def _record(context, out_dir, storage, **selection):
    """Start a recorder before the publishers exist (topics appear later), publish N each."""
    recorder = Recorder(None, out_dir, storage=storage, flush_period=0.1, **selection)
    recorder.start()
    pubs = SyntheticPublishers(context, joint_topics=[JOINT, OTHER], time_topics=[EVENTS],
                               count=N)
    try:
        pubs.spin_in_thread()
        assert recorder.wait_for_topics([JOINT, EVENTS], timeout=15.0), recorder.subscribed
        assert pubs.wait_for_subscribers(1, timeout=15.0, topics=(JOINT, EVENTS))
        hashes = {t: str(pubs.node.get_publishers_info_by_topic(t)[0].topic_type_hash)
                  for t in (JOINT, EVENTS)}
        pubs.start()
        assert pubs.done.wait(20.0)
        assert recorder.wait_for_counts({JOINT: N, EVENTS: N}, timeout=10.0), recorder.counts
        sent = dict(pubs.sent)
    finally:
        counts = recorder.stop()
        pubs.close()
    assert sent[JOINT] == sent[EVENTS] == N
    assert counts == {JOINT: N, EVENTS: N}
    return hashes


def _check_metadata(out_dir, storage, hashes):
    meta = read_metadata(out_dir)
    assert meta['version'] == 9
    assert meta['ros_distro'] == 'jazzy'
    assert meta['storage_identifier'] == storage
    assert meta['message_count'] == 2 * N
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(topics) == {JOINT, EVENTS}
    for name, t in topics.items():
        assert t['message_count'] == N
        tm = t['topic_metadata']
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'] == hashes[name]
        assert tm['type'] == ('sensor_msgs/msg/TimeReference' if name == EVENTS
                              else 'sensor_msgs/msg/JointState')
        assert tm['type_description_hash'] == typestore().hash_rihs01(tm['type'])
        (qos,) = tm['offered_qos_profiles']
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert qos['liveliness'] == 'automatic'
    assert meta['duration']['nanoseconds'] > 0
    assert len(meta['relative_file_paths']) == 1


def _read_rosbags(out_dir):
    store = typestore()
    found = {}
    with Reader(out_dir) as reader:
        for conn, _stamp, data in reader.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            found.setdefault(conn.topic, []).append((conn.msgtype, msg_to_dict(msg)))
    return found


def _check_found(found, joint_type='sensor_msgs/msg/JointState'):
    assert set(found) == {JOINT, EVENTS}
    for topic, items in found.items():
        assert len(items) == N
        ks = sorted(int(d['header']['frame_id']) for _, d in items)
        assert ks == list(range(N))
        for msgtype, d in items:
            assert d == _reference(topic, int(d['header']['frame_id'])), (topic, d)
            assert msgtype == ('sensor_msgs/msg/TimeReference' if topic == EVENTS
                               else joint_type)


def test_record_mcap_regex_and_late_topics(context, tmp_path):
    out = tmp_path / 'bag'
    hashes = _record(context, out, 'mcap', regex=r'^/rec/(valve|events)')
    _check_metadata(out, 'mcap', hashes)
    _check_found(_read_rosbags(out))

    # Independent reader: mcap + mcap-ros2-support.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    (mcap_file,) = list(out.glob('*.mcap'))
    found = {}
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            if channel.topic == EVENTS:
                d = {'header': {'stamp': {'sec': decoded.header.stamp.sec,
                                          'nanosec': decoded.header.stamp.nanosec},
                                'frame_id': decoded.header.frame_id},
                     'time_ref': {'sec': decoded.time_ref.sec,
                                  'nanosec': decoded.time_ref.nanosec},
                     'source': decoded.source}
            else:
                d = {'header': {'stamp': {'sec': decoded.header.stamp.sec,
                                          'nanosec': decoded.header.stamp.nanosec},
                                'frame_id': decoded.header.frame_id},
                     'name': list(decoded.name), 'position': list(decoded.position),
                     'velocity': list(decoded.velocity), 'effort': list(decoded.effort)}
            found.setdefault(channel.topic, []).append((schema.name, d))
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'] == hashes[channel.topic]
            assert 'reliability: reliable' in channel.metadata['offered_qos_profiles']
        summary = reader.get_summary()
        assert sum(summary.statistics.channel_message_counts.values()) == 2 * N
    _check_found(found)

    text = bag_info_text(out)
    assert 'Storage id:        mcap' in text
    assert 'ROS Distro:        jazzy' in text
    assert f'Messages:          {2 * N}' in text
    assert (f'Topic: {JOINT} | Type: sensor_msgs/msg/JointState | Count: {N} | '
            'Serialization Format: cdr') in text


def test_record_sqlite3_topic_list(context, tmp_path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState, TimeReference
    out = tmp_path / 'bag'
    hashes = _record(context, out, 'sqlite3', topics=[JOINT, EVENTS.lstrip('/')])
    _check_metadata(out, 'sqlite3', hashes)
    _check_found(_read_rosbags(out))

    # Independent reader: plain sqlite3, messages decoded by rclpy's own deserializer.
    (db,) = list(out.glob('*.db3'))
    conn = sqlite3.connect(str(db))
    try:
        rows = conn.execute('SELECT topics.name, topics.type, topics.type_description_hash, '
                            'messages.data FROM messages JOIN topics ON '
                            'messages.topic_id = topics.id').fetchall()
        distro = conn.execute('SELECT ros_distro FROM schema').fetchone()[0]
    finally:
        conn.close()
    assert distro == 'jazzy'
    found = {}
    for name, msgtype, rihs01, data in rows:
        cls = TimeReference if msgtype.endswith('TimeReference') else JointState
        found.setdefault(name, []).append((msgtype, msg_to_dict(deserialize_message(data, cls))))
        assert rihs01 == hashes[name]
    _check_found(found)


def test_existing_bag_not_overwritten(tmp_path):
    out = tmp_path / 'bag'
    out.mkdir()
    (out / 'keep.txt').write_text('precious')
    with pytest.raises(BagError, match='exists already'):
        Recorder(None, out).start()
    with pytest.raises(BagError, match='not a bag'):  # --overwrite never removes a non-bag
        Recorder(None, out, overwrite=True).start()
    assert (out / 'keep.txt').read_text() == 'precious'

    bag = tmp_path / 'old_bag'
    writer = BagWriter(bag)
    writer.open()
    writer.close()
    before = (bag / 'metadata.yaml').read_text()
    with pytest.raises(BagError, match='exists already'):
        Recorder(None, bag).start()
    assert (bag / 'metadata.yaml').read_text() == before
    recorder = Recorder(None, bag, overwrite=True, regex='^/nothing$')
    recorder.start()
    assert recorder.stop() == {}
    assert yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['message_count'] == 0


def test_unwritable_output_is_a_clear_error(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    with pytest.raises(BagError, match='cannot create bag'):
        Recorder(None, blocker / 'bag').start()
