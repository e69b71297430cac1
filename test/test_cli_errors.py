"""
A user's mistake never shows a traceback: one line naming the culprit, exit status 2 or 1.

Every ``ceva-bench`` subcommand is called in-process (``cli.main``) with a mistake of each kind
a user makes (a malformed option, an invalid ROS name, an output path that cannot be written,
a bag that is missing, empty, unclosed, truncated or corrupt), and each test asserts the exit
status, that stderr is exactly one line naming the argument, path or file, and that no
traceback was printed. Output paths are checked before any work starts: the run's graph, the
calibration and the experiments are never reached (they are replaced by stubs that fail the
test if called). ``run --record`` fails when its recorder process died during the run.
"""

import os
from pathlib import Path
import random
import shutil
import subprocess
import sys
import threading

from ceva_ros import cli
from ceva_ros.recording.baginfo import inspect_bag
from ceva_ros.recording.bagio import BagWriter, msgdef_and_hash, typestore
import numpy as np
import pytest

N = 400  # messages per topic of the test bags


def _js(k, names, position):
    store = typestore()
    Time = store.types['builtin_interfaces/msg/Time']
    Header = store.types['std_msgs/msg/Header']
    msg = store.types['sensor_msgs/msg/JointState'](
        header=Header(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=''),
        name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
    return store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def write_bag(path, storage='mcap', n=N):
    """Write a small bag: /valve/state and /servo/command, ``n`` messages each."""
    msgdef, rihs01 = msgdef_and_hash('sensor_msgs/msg/JointState')
    w = BagWriter(path, storage)
    w.open()
    conns = [w.add_connection(t, 'sensor_msgs/msg/JointState', msgdef=msgdef, rihs01=rihs01)
             for t in ('/valve/state', '/servo/command')]
    for k in range(n):
        w.write(conns[0], (1000 + k) * 1_000_000, _js(k, ['valve'], [k * 1e-6]))
        w.write(conns[1], (1000 + k) * 1_000_000, _js(k, ['servo_valve'], [12.0 * (k % 2)]))
    w.close()
    return Path(path)


def _storage(bag):
    return next(p for p in Path(bag).iterdir() if p.suffix in ('.mcap', '.db3'))


def _truncate(bag, share=0.6):
    f = _storage(bag)
    data = f.read_bytes()
    f.write_bytes(data[:int(len(data) * share)])


def _scramble(bag, start_share=0.4, size=3000, seed=1):
    f = _storage(bag)
    data = bytearray(f.read_bytes())
    start = int(len(data) * start_share)
    rng = random.Random(seed)
    data[start:start + size] = bytes(rng.randrange(256) for _ in range(size))
    f.write_bytes(bytes(data))


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Bags in every state ``bag info`` tells apart (MCAP and sqlite3)."""
    root = tmp_path_factory.mktemp('cli_bags')
    out = {'good': write_bag(root / 'good'), 'good_sqlite': write_bag(root / 'good_db', 'sqlite3')}
    out['truncated'] = write_bag(root / 'truncated')
    _truncate(out['truncated'])
    out['tail'] = write_bag(root / 'tail')  # only the summary and footer cut off
    f = _storage(out['tail'])
    f.write_bytes(f.read_bytes()[:-40])
    out['corrupt'] = write_bag(root / 'corrupt')
    _scramble(out['corrupt'])
    out['unclosed'] = write_bag(root / 'unclosed')
    (out['unclosed'] / 'metadata.yaml').unlink()
    out['empty'] = root / 'empty'
    out['empty'].mkdir()
    out['missing'] = root / 'missing'
    out['badmeta'] = write_bag(root / 'badmeta')
    (out['badmeta'] / 'metadata.yaml').write_bytes(b'\xff\xfe not: [yaml')
    out['sqlite_truncated'] = write_bag(root / 'sqlite_truncated', 'sqlite3')
    _truncate(out['sqlite_truncated'], 0.5)
    out['sqlite_corrupt'] = write_bag(root / 'sqlite_corrupt', 'sqlite3')
    _scramble(out['sqlite_corrupt'], 0.3, 20000)
    out['zero'] = write_bag(root / 'zero')
    _storage(out['zero']).write_bytes(b'')
    out['no_messages'] = write_bag(root / 'no_messages', n=0)
    return out


@pytest.fixture
def no_work(monkeypatch):
    """Replace the long-running back ends: reaching one fails the test."""
    def forbidden(*_a, **_k):
        raise AssertionError('work started although an argument was refused')
    import ceva_ros.commands.calibrate as calibrate
    import ceva_ros.commands.experiment as experiment
    import ceva_ros.harness as harness
    monkeypatch.setattr(harness, 'run_graph', forbidden, raising=False)
    monkeypatch.setattr(calibrate, 'calibration_rows', forbidden)
    monkeypatch.setattr(experiment, 'run_experiment', forbidden)
    monkeypatch.setattr(experiment, 'run_experiments', forbidden, raising=False)


def call(argv, capfd):
    """Run ``ceva-bench ARGV`` in-process; return (status, stdout, stderr)."""
    capfd.readouterr()
    rc = cli.main(argv)
    out, err = capfd.readouterr()
    return rc, out, err


def one_line(err, *culprits):
    """Assert ``err`` is one line naming every culprit, and no traceback."""
    assert 'Traceback' not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for c in culprits:
        assert str(c) in lines[0], (c, err)
    return lines[0]


USAGE_CASES = [
    (['run', '--cycles', 'x'], '--cycles'),
    (['run', '--namespace', 'a b', '--cycles', '1'], "'a b'"),
    (['run', '--namespace', '/ceva//x'], '/ceva//x'),
    (['run', '--namespace', '/1st'], '/1st'),
    (['run', '--domain-id', '500'], '--domain-id'),
    (['run', '--settle', '-1'], '--settle'),
    (['run', '--mode', 'fast'], '--mode'),
    (['run', '--cycles', '0'], 'cycles'),
    (['run', '--rpm', 'nan'], 'rpm'),
    (['calibrate', '--profile', 'nope'], '--profile'),
    (['experiment', 'nope'], 'nope'),
    (['experiment', 'fig3', '--controller', 'improved'], '--controller'),
    (['experiment', 'fig14', '--controller', 'bogus'], '--controller'),
    (['record'], '--output'),
    (['record', '-o', 'x', '-e', '('], '--regex'),
    (['record', '-o', 'x', '--flush-period', '0'], '--flush-period'),
    (['record', '-o', 'x', 'bad topic'], "'bad topic'"),
    (['bag'], 'VERB'),
    (['bag', 'info'], 'bag'),
    (['topics', '--window', 'inf'], '--window'),
    (['echo', 'a b'], "'a b'"),
    (['echo', '/x', '--count', '-2'], '--count'),
    (['echo', '/x', '--timeout', 'nan'], '--timeout'),
    (['status', '--namespace', 'a-b'], "'a-b'"),
    (['status', '--timeout', '0'], '--timeout'),
    (['plot', 'b', '--out', 'x.png', '--max-cycles', '0'], '--max-cycles'),
    (['plot', 'b', '--out', 'x.png', '--labels', 'a,b'], '--labels'),
    (['plot', 'b', '--out', 'x.unknown'], 'x.unknown'),
    (['export', 'b', '--csv', 'out', '--topic', '/1a'], '/1a'),
    (['calibrate', '--json', 'a\x00b'], 'NUL'),
    (['run', '--report', 'a\x00b'], '--report'),
    (['plot', 'b', '--out', 'x\x00.png'], 'NUL'),
    (['export', 'b', '--csv', 'o\x00ut'], '--csv'),
    ([], 'COMMAND'),
    (['nope'], 'nope'),
]


@pytest.mark.parametrize('argv,culprit', USAGE_CASES, ids=[' '.join(a) for a, _ in USAGE_CASES])
def test_usage_error_is_one_line_and_status_2(argv, culprit, capfd, no_work, tmp_path,
                                              monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = call(argv, capfd)
    assert rc == 2, err
    one_line(err, culprit)


def test_output_paths_checked_before_any_work(tmp_path, capfd, no_work, bags, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocker = tmp_path / 'afile'
    blocker.write_text('')
    existing = tmp_path / 'bag_there'
    existing.mkdir()
    cases = [
        (['run', '--cycles', '1', '--report', 'afile/r.json'], '--report afile/r.json'),
        (['run', '--cycles', '1', '--report', str(tmp_path)], '--report'),
        (['run', '--cycles', '1', '--record', 'bag_there'], '--record bag_there'),
        (['run', '--cycles', '1', '--record', 'afile/bag'], '--record afile/bag'),
        (['calibrate', '--json', 'afile/c.json'], '--json afile/c.json'),
        (['experiment', 'fig3', '--out', 'afile'], '--out afile'),
        (['experiment', 'fig3', '--out', 'afile/sub'], '--out afile/sub'),
        (['plot', str(bags['good']), '--out', 'afile/p.png'], '--out afile/p.png'),
        (['plot', str(bags['good']), '--out', str(tmp_path)], '--out'),
        (['export', str(bags['good']), '--csv', 'afile'], '--csv afile'),
        (['record', '-o', 'bag_there'], 'bag_there'),
        (['record', '-o', 'afile/bag'], 'afile/bag'),
    ]
    for argv, culprit in cases:
        rc, _, err = call(argv, capfd)
        assert rc == 1, (argv, err)
        one_line(err, culprit)
    assert blocker.read_text() == '' and list(existing.iterdir()) == []


def test_report_inside_the_recorded_bag_is_refused(tmp_path, capfd, no_work):
    rc, _, err = call(['run', '--record', str(tmp_path / 'b'), '--report',
                       str(tmp_path / 'b' / 'r.json')], capfd)
    assert rc == 2
    one_line(err, '--report', '--record')


def test_unwritable_directory_is_named(tmp_path, capfd, no_work, bags, monkeypatch):
    locked = tmp_path / 'locked'
    locked.mkdir()
    real_access = os.access

    def access(path, mode, **kw):  # root may write anywhere: the refusal is simulated
        if Path(path).absolute() == locked.absolute() and mode & os.W_OK:
            return False
        return real_access(path, mode, **kw)
    monkeypatch.setattr(os, 'access', access)
    for argv, culprit in (
            (['run', '--report', str(locked / 'r.json')], f'directory {locked} is not writable'),
            (['plot', str(bags['good']), '--out', str(locked / 'p.png')], str(locked)),
            (['export', str(bags['good']), '--csv', str(locked)], str(locked)),
            (['record', '-o', str(locked / 'bag')], str(locked))):
        rc, _, err = call(argv, capfd)
        assert rc == 1, (argv, err)
        one_line(err, culprit)


def test_relative_namespace_is_made_absolute(capfd, monkeypatch):
    from ceva_ros import checks
    assert checks.namespace('--namespace', 'cyl1/intake') == '/cyl1/intake'
    assert checks.namespace('--namespace', '/') == '/'
    for bad in ('', '/a/', 'a b', '/a//b', '/9', '/a-b', '/ä', '/' + 'a' * 300):
        with pytest.raises(checks.UsageError, match='not a valid ROS namespace'):
            checks.namespace('--namespace', bad)


EMPTY_FAULTS = [
    ('', 'empty file (0 bytes)'),
    ('\n\n  \n', 'only blank lines'),
    ('# faults of the cold start\n  # (none yet)\n', 'only comments'),
    ('---\n', 'an empty YAML document'),
    ('[]\n', 'an empty list of faults'),
    ('faults: []  # to do\n', 'an empty list of faults'),
    ('faults:\n', 'an empty list of faults'),
]


@pytest.mark.parametrize('mode', ['lockstep', 'offline'])
@pytest.mark.parametrize('text,what', EMPTY_FAULTS, ids=[w for _, w in EMPTY_FAULTS])
def test_an_empty_faults_file_is_refused_in_one_line(text, what, mode, tmp_path, capfd,
                                                     no_work):
    path = tmp_path / 'faults.yaml'
    path.write_text(text)
    rc, out, err = call(['run', '--cycles', '1', '--mode', mode, '--faults', str(path)], capfd)
    assert rc == 2, err
    line = one_line(err, f'faults file {path}', what, 'no fault entries')
    assert line.startswith('ceva-bench run: --faults ') and out == ''


def test_domain_id_from_a_broken_environment(capfd, no_work, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', 'abc')
    rc, _, err = call(['run', '--cycles', '1'], capfd)
    assert rc == 2
    one_line(err, "ROS_DOMAIN_ID='abc'")


VERDICTS = {
    'good': 'ok', 'good_sqlite': 'ok', 'truncated': 'truncated', 'tail': 'truncated',
    'corrupt': 'corrupt', 'unclosed': 'unclosed', 'empty': 'empty', 'missing': 'missing',
    'badmeta': 'corrupt', 'sqlite_truncated': 'truncated', 'sqlite_corrupt': 'corrupt',
    'zero': 'truncated', 'no_messages': 'empty',
}


def test_inspect_tells_every_bag_state_apart(bags):
    for name, verdict in VERDICTS.items():
        found = inspect_bag(bags[name])
        assert found.verdict == verdict, (name, found.verdict, found.reason)
        if verdict == 'ok':
            assert found.messages == 2 * N and found.reason == ''
        else:
            assert str(bags[name]) in found.reason and verdict in found.reason
            assert found.messages < 2 * N or name in ('tail', 'badmeta', 'unclosed')
    # what is counted is what a reader can read: every message before the damage
    assert 0 < inspect_bag(bags['corrupt']).messages < 2 * N
    assert inspect_bag(bags['unclosed']).messages == 2 * N
    assert inspect_bag(bags['tail']).messages == 2 * N
    assert inspect_bag(bags['truncated']).messages < 2 * N


def test_bag_info_verdicts(bags, capfd):
    for name, verdict in VERDICTS.items():
        rc, out, err = call(['bag', 'info', str(bags[name])], capfd)
        if verdict == 'ok':
            assert rc == 0 and err == '', err
            assert f'Messages:          {2 * N}' in out
            continue
        assert rc == 1, (name, err)
        line = one_line(err, bags[name], verdict)
        if name in ('missing', 'empty'):
            assert out == ''
        else:  # the summary counts only what is readable
            readable = inspect_bag(bags[name]).messages
            assert f'Messages:          {readable}' in out, (name, out)
        if verdict == 'unclosed':
            assert 'bag repair' in line
        assert 'did not close' not in line or verdict == 'unclosed'


def test_truncated_bag_repaired_keeps_what_is_readable(bags, tmp_path, capfd):
    bag = tmp_path / 'copy'
    shutil.copytree(bags['corrupt'], bag)
    readable = inspect_bag(bag).messages
    rc, _, err = call(['bag', 'repair', str(bag)], capfd)
    assert rc == 1
    one_line(err, 'metadata.yaml exists', '--force')
    rc, out, err = call(['bag', 'repair', '--force', str(bag)], capfd)
    assert rc == 0, err
    assert f'({readable} messages on 2 topics)' in out
    found = inspect_bag(bag)
    assert found.ok and found.messages == readable


@pytest.mark.parametrize('name', ['truncated', 'tail', 'corrupt', 'unclosed', 'empty', 'missing',
                                  'badmeta', 'sqlite_truncated', 'sqlite_corrupt', 'zero',
                                  'no_messages'])
def test_plot_and_export_of_a_broken_bag_give_one_line(name, bags, tmp_path, capfd):
    verdict = VERDICTS[name]
    rc, _, err = call(['plot', str(bags[name]), '--out', str(tmp_path / 'p.png')], capfd)
    assert rc == 1
    one_line(err, bags[name], verdict)
    assert not (tmp_path / 'p.png').exists()
    rc, _, err = call(['export', str(bags[name]), '--csv', str(tmp_path / 'csv'), '--quiet'],
                      capfd)
    assert rc == 1
    one_line(err, bags[name], verdict)


def test_export_of_corrupt_message_bytes_gives_one_line(tmp_path, capfd):
    """A bag whose records are intact but one message's bytes are not a JointState."""
    msgdef, rihs01 = msgdef_and_hash('sensor_msgs/msg/JointState')
    bag = tmp_path / 'bad_bytes'
    w = BagWriter(bag)
    w.open()
    c = w.add_connection('/valve/state', 'sensor_msgs/msg/JointState', msgdef=msgdef,
                         rihs01=rihs01)
    w.write(c, 1, _js(0, ['valve'], [0.0]))
    w.write(c, 2, b'\x00\x01\x00\x00' + bytes([0xff] * 40))
    w.close()
    assert inspect_bag(bag).ok  # structurally fine: only decoding finds it
    rc, _, err = call(['export', str(bag), '--csv', str(tmp_path / 'csv'), '--quiet'], capfd)
    assert rc == 1
    one_line(err, str(bag), '/valve/state', 'cannot decode')
    rc, _, err = call(['plot', str(bag), '--out', str(tmp_path / 'p.png')], capfd)
    assert rc == 1
    one_line(err, str(bag), '/valve/state', 'cannot decode')


def test_export_unknown_topic_is_named(bags, tmp_path, capfd):
    rc, _, err = call(['export', str(bags['good']), '--csv', str(tmp_path / 'c'), '--topic',
                       '/nope'], capfd)
    assert rc == 1
    one_line(err, '--topic /nope', '/valve/state')


def test_plot_title_with_dollar_signs_draws(bags, tmp_path, capfd):
    out = tmp_path / 'p.png'
    rc, _, err = call(['plot', str(bags['good']), '--out', str(out), '--title', 'cost $5',
                       '--labels', '$x'], capfd)
    assert rc == 0, err
    assert out.stat().st_size > 1000


def test_unexpected_exception_is_one_line_with_a_hint(capfd, monkeypatch):
    import ceva_ros.commands.bag as bag_cmd

    def boom(_args):
        raise RuntimeError('boom\nsecond line')
    monkeypatch.setattr(bag_cmd, 'inspect_bag', boom, raising=False)
    import ceva_ros.recording.baginfo as baginfo
    monkeypatch.setattr(baginfo, 'inspect_bag', boom)
    rc, _, err = call(['bag', 'info', 'x'], capfd)
    assert rc == 1
    line = one_line(err, 'ceva-bench bag: unexpected error: RuntimeError: boom second line',
                    '--debug', 'CEVA_DEBUG=1')
    assert line.startswith('ceva-bench bag:')
    rc, _, err = call(['--debug', 'bag', 'info', 'x'], capfd)
    assert rc == 1 and 'Traceback' in err and 'boom' in err
    rc, _, err = call(['bag', 'info', 'x', '--debug'], capfd)
    assert rc == 1 and 'Traceback' in err
    monkeypatch.setenv('CEVA_DEBUG', '1')
    rc, _, err = call(['bag', 'info', 'x'], capfd)
    assert rc == 1 and 'Traceback' in err


def test_interrupt_is_one_line_status_130(capfd, monkeypatch):
    import ceva_ros.recording.baginfo as baginfo

    def interrupted(_bag):
        raise KeyboardInterrupt
    monkeypatch.setattr(baginfo, 'inspect_bag', interrupted)
    rc, _, err = call(['bag', 'info', 'x'], capfd)
    assert rc == 130
    one_line(err, 'interrupted')


def test_entry_point_process_gives_one_line(tmp_path):
    """The real executable: a usage error and a failure, each one line, no traceback."""
    env = dict(os.environ)
    for argv, status, culprit in ((['run', '--namespace', 'a b'], 2, "'a b'"),
                                  (['bag', 'info', str(tmp_path / 'none')], 1, 'missing')):
        r = subprocess.run([sys.executable, '-m', 'ceva_ros.cli'] + argv, capture_output=True,
                           text=True, timeout=60, env=env)
        assert r.returncode == status, r.stderr
        one_line(r.stderr, culprit)


# --- run --record: the recorder died ----------------------------------------------------------

REPORT = {'scenario': {}, 'cycles': [], 'summary': {'samples': 10}, 'timing': {}}


@pytest.fixture
def fake_graph(monkeypatch, tmp_path):
    """Run ``ceva-bench run`` with a stub graph that writes its bag with the real writer."""
    import ceva_ros.harness as harness
    from ceva_ros.recording.runbag import write_run_bag
    from ceva_ros.ros.samplelog import LogReader
    behaviour = {'full': False}

    def run_graph(*_a, record=None, **_k):
        report = dict(REPORT)
        if record is not None:
            try:
                if behaviour['full']:
                    raise OSError(28, 'No space left on device')
                counts = write_run_bag(record, LogReader(str(tmp_path / 'no_logs')), '/ceva')
                report['bag'] = {'path': record, 'messages': sum(counts.values()),
                                 'topics': len(counts)}
            except OSError as exc:
                report['bag'] = {'path': record, 'error': str(exc)}
        return report
    monkeypatch.setattr(harness, 'run_graph', run_graph, raising=False)
    return behaviour


def test_run_record_fails_in_one_line_when_the_bag_cannot_be_written(tmp_path, capfd,
                                                                     fake_graph):
    fake_graph['full'] = True
    bag, report = tmp_path / 'bag', tmp_path / 'report.json'
    rc, _, err = call(['run', '--cycles', '3', '--record', str(bag), '--report', str(report)],
                      capfd)
    assert rc == 1, err
    assert 'Traceback' not in err
    lines = [ln for ln in err.splitlines() if 'No space left on device' in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith('ceva-bench run: --record') and str(bag) in lines[0]
    assert report.is_file()  # the results are not lost


def test_run_record_writes_a_closed_bag(tmp_path, capfd, fake_graph):
    bag = tmp_path / 'bag'
    rc, _, err = call(['run', '--cycles', '3', '--record', str(bag)], capfd)
    assert rc == 0, err
    assert f'recorded {bag}' in err
    assert (bag / 'metadata.yaml').is_file()  # closed (the stub graph recorded nothing)
    assert inspect_bag(bag).verdict in ('ok', 'empty')


# --- echo of a live topic with corrupt bytes --------------------------------------------------

def test_echo_of_corrupt_bytes_gives_one_line(context, capfd):
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    node = Node('garbage_publisher', context=context)
    pub = node.create_publisher(JointState, '/cli_errors/garbage', 10)
    node.create_timer(0.02, lambda: pub.publish(b'\x00\x01\x00\x00' + bytes([0xff] * 40)))
    ex = EventsExecutor(context=context)
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
    t = threading.Thread(target=spin, daemon=True)
    t.start()
    try:
        rc, _, err = call(['echo', '/cli_errors/garbage', '--timeout', '20', '--duration', '30'],
                          capfd)
    finally:
        stop.set()
        t.join(5)
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert rc == 1
    one_line(err, '/cli_errors/garbage', 'cannot be decoded', 'sensor_msgs/msg/JointState')


def test_the_experiment_command_names_every_experiment_without_importing_them():
    """Its choices are ``ceva_ros.experiments``'s (named in the command: a light import)."""
    from ceva_ros.commands import experiment
    from ceva_ros.experiments import PLANS, SWEEP_CONTROLLERS
    assert experiment.NAMES == tuple(PLANS)
    assert experiment.CONTROLLERS == tuple(SWEEP_CONTROLLERS)
    code = ('import sys; import ceva_ros.cli as c; c.build_parser(); print(any('
            'm.startswith(("matplotlib", "ceva_ros.experiments")) for m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == 'False', out.stderr
