"""
The bench records itself: process groups' sample logs, the run's bag from them, offline runs.

A group's log is read up to its last complete chunk (a process killed while writing loses
only the samples after it); the report of a lockstep run in two processes is computed from
the groups' logs with no DDS reader added to the graph, and equals the offline bench; the bag
written from the logs holds every sample of every wire, with the header stamps as log times
(``k * Ts`` from 0 in lockstep); ``ceva-bench run --mode offline`` writes the cycles a
lockstep run gives; a lockstep run that lost a sample ends non-zero naming the wire.
"""

import json
import math
import os

from ceva_ros.cli import main
from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.wiring import WIRES
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from ceva_ros.ros.samplelog import chunks, LogReader, SampleLog
import pytest

KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps')


def _same(a, b):
    def eq(x, y):
        return x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
    return len(a) == len(b) and all(eq(r[k], s[k]) for r, s in zip(a, b) for k in KEYS)


def _payload(k):
    return (k // 1000, (k % 1000) * 1_000_000, (0.001 * k,), (), ())


def test_a_log_file_is_read_up_to_its_last_complete_chunk(tmp_path):
    path = str(tmp_path / 'g.1.samples')
    log = SampleLog('g', path, flush_samples=10)
    out = log.output('valve_state').append
    for k in range(35):  # chunks after samples 10, 20, 30 (the first sets the grid at 0)
        out(_payload(k))
        log.after_sample(k)
    assert log.chunks == 3
    got = [p for c in chunks(path) for p in c['outputs'].get('valve_state', [])]
    assert got == [_payload(k) for k in range(31)]
    size = os.path.getsize(path)
    log.finish(k0=0, ticks=35)
    full = os.path.getsize(path)
    with open(path, 'r+b') as f:  # a process killed while it wrote its last chunk
        f.truncate(size + (full - size) // 2)
    reader = LogReader(str(tmp_path))
    assert reader.update() == 3
    assert reader.outputs['valve_state'] == [_payload(k) for k in range(31)]
    assert reader.done == {}  # its last chunk never completed


def test_a_file_log_keeps_in_memory_only_what_its_file_does_not_hold(tmp_path):
    """10,000 samples in chunks of 250: memory holds at most a chunk, the file holds all."""
    path = str(tmp_path / 'g.3.samples')
    log = SampleLog('g', path, flush_samples=250)
    out = log.output('valve_state').append
    taken = log.taken('servo_command').append
    late = log.gap('plant_emulator servo/command').append
    most = 0
    for k in range(10_000):
        out(_payload(k))
        taken(b'%d' % k)
        if k % 7 == 0:
            late(k)
        log.after_sample(k)
        most = max(most, len(log.outputs['valve_state']), len(log.inputs['servo_command']))
    assert most <= 251
    log.finish(k0=0, ticks=10_000)
    assert log.outputs['valve_state'] == [] and log.inputs['servo_command'] == []
    reader = LogReader(str(tmp_path))
    reader.update()
    assert reader.outputs['valve_state'] == [_payload(k) for k in range(10_000)]
    assert reader.inputs['servo_command'] == [b'%d' % k for k in range(10_000)]
    assert reader.gaps['plant_emulator servo/command'] == list(range(0, 10_000, 7))
    mem = SampleLog('h')  # (in memory: an in-process group's log keeps everything)
    mem.output('valve_state').extend(_payload(k) for k in range(300))
    for k in range(300):
        mem.after_sample(k)
    assert len(mem.outputs['valve_state']) == 300


def test_a_log_in_memory_keeps_the_young_generation_small():
    """
    An in-process group's log collects the youngest generation itself, a little at a time.

    So the collector never faces a second of records at once in the 1 kHz loop. Automatic
    collection is held off (a threshold of 100,000) to see the log's own: without it the
    young generation would grow by the 20 new tuples of each of the 2,000 samples.
    """
    import gc
    before = gc.get_threshold()
    gc.collect()
    gc.set_threshold(100_000, 50, 1_000_000_000)
    try:
        log = SampleLog('h')
        outs = [log.output(key).append for key in list(WIRES)[:4]]
        most = 0
        for k in range(2_000):
            for out in outs:
                out(_payload(k))
            log.after_sample(k)
            most = max(most, gc.get_count()[0])
    finally:
        gc.set_threshold(*before)
    assert len(log.outputs[list(WIRES)[0]]) == 2_000  # (kept: the run's report reads them)
    assert most < 2_500, f'the young generation reached {most} objects'


def test_the_reader_follows_a_log_as_it_grows_and_sees_its_end(tmp_path):
    log = SampleLog('g', str(tmp_path / 'g.2.samples'), flush_samples=5)
    reader = LogReader(str(tmp_path))
    out = log.output('b_hat').append
    for k in range(12):
        out(_payload(k))
        log.after_sample(k)
        reader.update()
        assert len(reader.outputs.get('b_hat', [])) == (0 if k < 5 else 6 if k < 10 else 11)
    log.finish(k0=0, ticks=12)
    reader.update()
    assert len(reader.outputs['b_hat']) == 12
    assert list(reader.done.values())[0]['ticks'] == 12


def test_lockstep_bench_records_itself_and_its_bag_holds_every_sample(tmp_path):
    sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='paper-sensorless')
    bag = tmp_path / 'bag'
    with Graph(sc, 'lockstep', 'bench', namespace='/selfrec') as g:
        # nothing but the consuming group listens to a wire: no reader of the harness's own;
        # the hardware's three wires to the MicroAutoBox travel on its cable
        ns = '/selfrec'
        on_cable = {'laser_lift', 'open_detector_state', 'close_detector_state'}
        for key, wire in WIRES.items():
            cross = {g.group_of(c) for c in wire.consumers} - {g.group_of(wire.producer)}
            name = f'{ns}/{topics.topic(key).name}'
            want = 0 if key in on_cable else len(cross)
            assert g.collector.count_subscribers(name) == want, name
        assert g.collector.count_subscribers(f'{ns}/_cable/plant_emulator') == 1
        g.run()
        cycles = g.cycles()
        counts = g.write_bag(str(bag))
        n, k0, log_dir = g.samples_run, g.k0, g.log_dir
        assert len([f for f in os.listdir(log_dir) if f.endswith('.samples')]) == 2
    assert not os.path.exists(log_dir)  # the logs go with the graph
    assert _same(cycles, Bench(sc).run().cycles())
    from rosbags.highlevel import AnyReader
    ts_ns = 1_000_000
    with AnyReader([bag]) as reader:
        by_topic = {}
        for conn, log_ns, data in reader.messages():
            msg = reader.deserialize(data, conn.msgtype)
            if conn.msgtype == 'sensor_msgs/msg/JointState':
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                assert log_ns == stamp  # log time = sample time
                by_topic.setdefault(conn.topic, []).append(stamp // ts_ns)
    wires = [f'/selfrec/{topics.topic(key).name}' for key in WIRES]
    assert sorted(by_topic) == sorted(wires)
    for name in wires:
        assert by_topic[name] == list(range(k0, k0 + n)), name  # every sample, once, in order
        assert counts[name] == n
    assert k0 == 0


def test_offline_run_writes_the_cycles_of_a_lockstep_run(tmp_path):
    report = tmp_path / 'offline.json'
    rc = main(['run', '--mode', 'offline', '--oil-temp', '5', '--cycles', '4', '--controller',
               'improved', '--report', str(report)])
    assert rc == 0
    got = json.loads(report.read_text())
    sc = Scenario(oil_temp_c=5.0, cycles=4, controller='improved')
    with Graph(sc, 'lockstep', 'one', namespace='/offline_vs') as g:
        g.run()
        lock = g.report(settle=4 // 3)
    assert _same(got['cycles'], lock['cycles'])
    assert got['summary']['mode'] == 'offline' and got['summary']['samples'] == lock[
        'summary']['samples']
    assert got['summary']['final_K'] == lock['summary']['final_K']


@pytest.mark.parametrize('argv, word', [
    (['--record', 'bag_dir'], '--record'), (['--external', 'timing_controller'], '--external')])
def test_offline_refuses_what_needs_ros_in_one_line(tmp_path, capfd, argv, word):
    argv = [str(tmp_path / a) if a == 'bag_dir' else a for a in argv]
    rc = main(['run', '--mode', 'offline', '--cycles', '1', *argv])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and word in err[0] and 'offline' in err[0]


def test_a_lockstep_run_that_lost_samples_ends_non_zero_naming_the_wire(monkeypatch, capfd):
    import ceva_ros.harness as harness
    report = {'cycles': [], 'timing': {},
              'summary': {'samples': 100, 'missing_samples': {'servo_command': 0,
                                                              'b_hat': 90}}}
    monkeypatch.setattr(harness, 'run_graph', lambda *a, **k: report)
    rc = main(['run', '--mode', 'lockstep', '--cycles', '1', '--groups', 'bench'])
    err = capfd.readouterr().err
    assert rc == 1
    line = [ln for ln in err.splitlines() if 'lost samples' in ln]
    assert len(line) == 1 and 'b_hat (90)' in line[0] and 'servo_command' not in line[0]


_KILL_WHILE_WRITING = """
import os, signal, sys
from ceva_ros.recording import runbag
from ceva_ros.recording.bagio import BagWriter
from ceva_ros.ros.samplelog import LogReader
real_write, written = BagWriter.write, [0]
def write(self, conn, stamp, data):
    real_write(self, conn, stamp, data)
    written[0] += 1
    if written[0] == int(sys.argv[3]):
        os.kill(os.getpid(), signal.SIGKILL)  # a run killed while it writes its bag
BagWriter.write = write
reader = LogReader(sys.argv[1])
reader.update()
runbag.write_run_bag(sys.argv[2], reader, '/killed')
"""


def test_a_run_killed_while_writing_its_bag_leaves_it_repairable(tmp_path):
    """The bag's chunks are flushed as it is written: repair keeps every complete chunk."""
    import subprocess
    import sys
    from ceva_ros.recording import runbag
    from ceva_ros.recording.baginfo import inspect_bag
    from ceva_ros.recording.repair import repair_bag
    logs = tmp_path / 'logs'
    logs.mkdir()
    log = SampleLog('g', str(logs / 'g.1.samples'))
    n = 12000
    for key in ('valve_state', 'servo_command', 'b_hat', 'laser_lift'):
        out = log.output(key).append
        layout = topics.topic(key).layout
        sizes = {f: len(layout.joints) if f in layout.fields else 0
                 for f in ('position', 'velocity', 'effort')}
        for k in range(n):
            out((k // 1000, (k % 1000) * 1_000_000, (0.001 * k,) * sizes['position'],
                 (0.5,) * sizes['velocity'], (1.0,) * sizes['effort']))
    log.finish(k0=0, ticks=n)
    bag = tmp_path / 'bag'
    kill_at = 2 * runbag.CHUNK_MESSAGES + 123  # 4 x 12000 messages, killed in the third chunk
    p = subprocess.run([sys.executable, '-c', _KILL_WHILE_WRITING, str(logs), str(bag),
                        str(kill_at)], capture_output=True, text=True, timeout=120)
    assert p.returncode == -9, p.stderr
    assert inspect_bag(bag).verdict in ('unclosed', 'truncated')  # killed: no metadata
    fixed = repair_bag(bag, force=True)
    assert 2 * runbag.CHUNK_MESSAGES <= fixed['messages'] <= kill_at
    assert inspect_bag(bag).verdict == 'ok'
