"""
``ceva-bench plot`` and ``ceva-bench export`` on synthetic bags written here.

The bag holds ``valve/state``, ``servo/command``, ``controller/status``, ``identifier/b_hat``
and ``ecu/desired`` (JointState, channel names as in ``ceva_ros.ros.topics``) over known engine
cycles, so the cycle split, the per-cycle values and the CSV rows are checked against the
numbers written.
"""

import csv

from ceva_ros.cli import main as cli_main
from ceva_ros.commands.export import csv_name
from ceva_ros.commands.plot import load_run
from ceva_ros.recording.bagio import BagWriter, msgdef_and_hash, typestore
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

CYCLES = 5
PERIOD = 120      # samples per engine cycle (1000 rpm, four-stroke: 120 ms)
ON = 40           # samples of command on per cycle
LEAD = 10         # the bag starts 10 samples before the first opening command edge
TS = 1e-3


def _js(k, names, position=(), velocity=(), effort=()):
    """Serialize a JointState with rosbags (rclpy's serializer pads the payload)."""
    store = typestore()
    Time = store.types['builtin_interfaces/msg/Time']
    Header = store.types['std_msgs/msg/Header']
    msg = store.types['sensor_msgs/msg/JointState'](
        header=Header(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=''),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64))
    return store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def _rclpy_js(k, names, position=()):
    """Serialize a JointState with rclpy (exercises the readers' lenient fallback)."""
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
    m.name = list(names)
    m.position = [float(v) for v in position]
    return serialize_message(m)


def lift_of(i):
    """Trapezoid lift [m] of sample i: opens over 6 samples after the edge, closes after ON."""
    j = (i - LEAD) % PERIOD
    return 8e-3 * min(1.0, j / 6) if j < ON else 8e-3 * max(0.0, 1 - (j - ON) / 5)


def write_bag(path, with_status=True, offset=1000):
    msgdef, rihs01 = msgdef_and_hash('sensor_msgs/msg/JointState')
    w = BagWriter(path)
    w.open()
    names = ['valve/state', 'servo/command', 'identifier/b_hat', 'ecu/desired', 'ragged']
    if with_status:
        names.append('controller/status')
    conns = {n: w.add_connection('/' + n, 'sensor_msgs/msg/JointState', msgdef=msgdef,
                                 rihs01=rihs01) for n in names}
    for i in range(CYCLES * PERIOD):
        k = offset + i
        cyc = max(0, (i - LEAD) // PERIOD)
        ns = k * 1_000_000
        j = (i - LEAD) % PERIOD
        v = 12.0 if j < ON else 0.0
        w.write(conns['servo/command'], ns, (_js(k, ['servo_valve'], effort=[v])))
        w.write(conns['valve/state'], ns, (_js(
            k, ['valve', 'p1', 'p2', 'seated', 'full_open'],
            position=[lift_of(i), 1e5, 2e5, 0, 0], velocity=[0.5 * (j < ON), 0, 0, 0, 0])))
        w.write(conns['identifier/b_hat'], ns, (_js(
            k, ['b_hat'], position=[80.0 - 10 * cyc])))
        start = offset + LEAD + cyc * PERIOD
        w.write(conns['ecu/desired'], ns, (_js(
            k, ['desired_open_sample', 'desired_close_sample'],
            position=[start + 6, start + ON + 5])))
        w.write(conns['ragged'], ns, _rclpy_js(k, ['a'] * (1 + i % 3),
                                               position=[i] * (1 + i % 3)))
        if with_status:
            w.write(conns['controller/status'], ns, (_js(
                k, ['K', 'e_timing_open_s', 'e_timing_close_s'],
                position=[min(cyc, 3), 1e-3 * (CYCLES - cyc), -1e-3 * cyc])))
    w.close()
    return path


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    return write_bag(root / 'cold'), write_bag(root / 'warm', with_status=False)


def test_load_run_splits_cycles_and_reads_per_cycle_values(bags):
    run = load_run(bags[0])
    assert run['missing'] == []
    assert len(run['cycles']) == CYCLES
    assert run['Ts'] == pytest.approx(TS, rel=1e-9)
    assert [len(c[0]) for c in run['cycles']] == [PERIOD] * (CYCLES - 1) + [PERIOD - LEAD]
    for tr, lf, _vel in run['cycles']:
        assert tr[0] == pytest.approx(0.0, abs=1e-6) and tr[1] == pytest.approx(1.0)
        assert lf.max() == pytest.approx(8.0)  # mm
    assert [d[0] for d in run['desired']] == pytest.approx([6.0] * CYCLES, abs=1e-6)
    assert [d[1] for d in run['desired']] == pytest.approx([ON + 5.0] * CYCLES, abs=1e-6)
    pc = run['per_cycle']
    assert list(pc['K']) == [0, 1, 2, 3, 3]
    assert list(pc['b_hat']) == pytest.approx([80, 70, 60, 50, 40])
    assert list(pc['e_timing_open_s']) == pytest.approx([1e-3 * (CYCLES - c)
                                                         for c in range(CYCLES)])


def test_plot_single_and_compare(bags, tmp_path, capsys):
    out = tmp_path / 'fig.png'
    assert cli_main(['plot', str(bags[0]), '--out', str(out)]) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and out.stat().st_size > 20000
    out2 = tmp_path / 'cmp.png'
    assert cli_main(['plot', str(bags[0]), '--compare', str(bags[1]), '--out', str(out2),
                     '--labels', '-3 C,40 C']) == 0
    text = capsys.readouterr().out
    assert f'{bags[1]}: {CYCLES} cycles; missing: controller/status' in text
    assert out2.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert cli_main(['plot', str(tmp_path / 'nope'), '--out', str(out2)]) == 1


def test_export_csv(bags, tmp_path, capsys):
    out = tmp_path / 'csv'
    assert cli_main(['export', str(bags[0]), '--csv', str(out)]) == 0
    assert 'export: 100.0 %' in capsys.readouterr().err
    with open(out / csv_name('/valve/state'), newline='') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == CYCLES * PERIOD
    assert list(rows[0])[:4] == ['timestamp', 'header.stamp.sec', 'header.stamp.nanosec',
                                 'header.frame_id']
    for i, row in enumerate(rows):
        assert int(row['timestamp']) == (1000 + i) * 1_000_000
        assert row['name[0]'] == 'valve' and row['name[4]'] == 'full_open'
        assert float(row['position[0]']) == lift_of(i)
    with open(out / csv_name('/ragged'), newline='') as f:  # sequence lengths vary
        rows = list(csv.DictReader(f))
    assert len(rows) == CYCLES * PERIOD
    assert rows[2]['position[2]'] == '2.0' and rows[0]['position[2]'] == ''
    assert sorted(p.name for p in out.iterdir()) == sorted(
        csv_name('/' + n) for n in ('valve/state', 'servo/command', 'identifier/b_hat',
                                    'ecu/desired', 'ragged', 'controller/status'))
