"""
The recorder in its own process: SIGINT / SIGTERM close the bag, SIGKILL then repair, errors.

The publishers run in this process (private context); the recorder is the ``bag_recorder``
executable started by ``RecorderProcess`` (inherits LOCALHOST and the test ROS_DOMAIN_ID).
Every wait is on an event with a bounded timeout: a matched subscription, the publishers' own
acknowledgement (``wait_for_all_acked``), or a line the recorder prints.
"""

import resource
import signal
import subprocess
import sys

from ceva_ros.recording.baginfo import read_metadata
from ceva_ros.recording.bagio import typestore
from ceva_ros.recording.mcapscan import scan_mcap
from ceva_ros.recording.msgconv import msg_to_dict
from ceva_ros.recording.process import RecorderProcess
from ceva_ros.recording.repair import repair_bag
from ceva_ros.recording.synthetic import (
    expected_joint_state, expected_time_reference, SyntheticPublishers)
import pytest
from rclpy.duration import Duration
from rosbags.rosbag2 import Reader

JOINT = '/proc_test/valve/state'
EVENTS = '/proc_test/events'


def _publish(context, recorder, count):
    """Publish ``count`` messages per topic once the recorder matched; wait for its acks."""
    pubs = SyntheticPublishers(context, joint_topics=[JOINT], time_topics=[EVENTS], count=count)
    pubs.spin_in_thread()
    try:
        assert pubs.wait_for_subscribers(1, timeout=20.0), (recorder.lines, recorder.errors)
        pubs.start()
        assert pubs.done.wait(30.0)
        for pub in list(pubs.joint.values()) + list(pubs.time.values()):
            assert pub.wait_for_all_acked(Duration(seconds=10))
        return dict(pubs.sent)
    finally:
        pubs.close()


def _read_back(bag):
    """Read a bag with rosbags; check every value against the reference; return counts."""
    store = typestore()
    counts = {}
    seen = {}
    with Reader(bag) as reader:
        for conn, _t, data in reader.messages():
            d = msg_to_dict(store.deserialize_cdr(data, conn.msgtype))
            k = int(d['header']['frame_id'])
            ref = expected_time_reference(k) if conn.topic == EVENTS else expected_joint_state(k)
            assert d == ref
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            seen.setdefault(conn.topic, set()).add(k)
    for topic, ks in seen.items():
        assert ks == set(range(len(ks))), f'{topic}: messages missing inside the bag'
    return counts


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_closes_bag_with_metadata(context, tmp_path, sig):
    bag = tmp_path / 'bag'
    recorder = RecorderProcess(bag, regex='^/proc_test/').start()
    try:
        sent = _publish(context, recorder, 300)
    finally:
        rc = recorder.stop(sig=sig)
    assert rc == 0, recorder.errors
    meta = read_metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == sent == {JOINT: 300, EVENTS: 300}
    assert meta['message_count'] == 600 and meta['ros_distro'] == 'jazzy'
    assert _read_back(bag) == sent
    assert any(line.startswith('closed bag') for line in recorder.lines)


def test_sigkill_then_repair(context, tmp_path):
    bag = tmp_path / 'bag'
    recorder = RecorderProcess(bag, regex='^/proc_test/',
                               extra_args=['--flush-period', '0.1', '--report-flush']).start()
    try:
        sent = _publish(context, recorder, 1500)
        # Every message reached the recorder; wait until a flush wrote them all, then kill.
        assert recorder.wait_for_line('flushed 3000', timeout=10.0), recorder.lines[-3:]
    finally:
        assert recorder.kill() == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    (mcap_file,) = list(bag.glob('*.mcap'))
    scan = scan_mcap(mcap_file)
    assert not scan.complete
    with pytest.raises(Exception):  # no summary: the stock readers refuse the bare file
        from mcap.reader import make_reader
        with open(mcap_file, 'rb') as f:
            list(make_reader(f).iter_messages())

    result = subprocess.run([sys.executable, '-m', 'ceva_ros.cli', 'bag', 'repair', str(bag)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'wrote metadata.yaml (3000 messages' in result.stdout
    meta = read_metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == sent == {JOINT: 1500, EVENTS: 1500}
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in meta['topics_with_message_count']}
    assert hashes[JOINT] == typestore().hash_rihs01('sensor_msgs/msg/JointState')
    assert _read_back(bag) == sent
    # The repaired file is a complete MCAP for the independent reader too.
    from mcap.reader import make_reader
    with open(mcap_file, 'rb') as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 3000
    assert repair_bag(bag, force=True)['messages'] == 3000


def _limit_file_size():  # runs in the child: files may not grow past 64 KiB (a "full disk")
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def test_full_disk_is_reported_and_exits_nonzero(context, tmp_path):
    bag = tmp_path / 'bag'
    cmd = [sys.executable, '-m', 'ceva_ros.recording.process', '-o', str(bag),
           '-e', '^/proc_test/', '--flush-period', '0.1']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_limit_file_size)
    pubs = SyntheticPublishers(context, joint_topics=[JOINT], time_topics=[EVENTS])
    pubs.spin_in_thread()
    try:
        assert pubs.wait_for_subscribers(1, timeout=20.0)
        pubs.start()  # unbounded: publishes until the recorder gives up
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        pubs.close()
    assert proc.returncode == 1, (out, err)
    assert 'writing bag' in err and 'failed' in err and 'File too large' in err, err


def test_cli_refuses_existing_and_unwritable(tmp_path):
    existing = tmp_path / 'bag'
    existing.mkdir()
    (existing / 'metadata.yaml').write_text('keep')
    r = subprocess.run([sys.executable, '-m', 'ceva_ros.cli', 'record', '-o', str(existing)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert 'exists already; not overwriting it (use --overwrite)' in r.stderr
    assert (existing / 'metadata.yaml').read_text() == 'keep'

    blocker = tmp_path / 'file'
    blocker.write_text('')
    r = subprocess.run([sys.executable, '-m', 'ceva_ros.recording.process', '-o',
                        str(blocker / 'bag')], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert f'cannot create bag {blocker / "bag"}' in r.stderr, r.stderr
