"""
Property-based tests (Hypothesis) of the message decoders and of the CLI's argument handling.

Decoders (``ceva_ros.ros.codec``, ``ceva_ros.ros.signals``): generated messages of any length,
names, non-finite and extreme values and stamps, random and truncated bytes. A valid message
round-trips (against rclpy's own serializer as the independent reference); everything else is
refused with the documented :class:`ceva_ros.ros.codec.InputRefused`, never another exception.

CLI (``ceva_ros.cli.main``): generated argument lists for every subcommand; no exception
escapes, the exit status is 0, 1 or 2, and nothing needed the last-resort handler (no
'unexpected error', no traceback). The long-running back ends (the node graph, the
calibration, the experiments, the recorder, drawing, a ROS graph node) are stubs; argument
parsing, the up-front checks and the bag checks are real.
"""

import contextlib
import math
from pathlib import Path
import shutil
import struct

from ceva_ros import checks, cli
from ceva_ros.ros import signals
from ceva_ros.ros.codec import (
    ClockCodec, decode_joint_state, InputRefused, JOINT_FIELDS, JointCodec, MALFORMED,
    read_stamp, TimeReferenceCodec)
from ceva_ros.ros.topics import (
    B_HAT_CHANNELS, DETECTOR_STATE_CHANNELS, ECU_DESIRED_CHANNELS, VALVE_STATE_CHANNELS)
from hypothesis import example, given, HealthCheck, settings, strategies as st
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference

# database=None: no example database in the work tree (a failure prints its example).
FAST = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
CLI = settings(max_examples=60, deadline=None, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                      HealthCheck.function_scoped_fixture])

REASONS = {MALFORMED, 'wrong names', 'wrong length'}

# --- strategies -------------------------------------------------------------------------------

#: Channel names: any text without NUL (a CDR string ends at its NUL), ASCII or not.
names_st = st.text(st.characters(blacklist_characters='\x00', blacklist_categories=('Cs',)),
                   max_size=12)
#: Doubles of every kind: NaN, infinities, -0.0, subnormals, the extremes.
floats_st = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [0.0, -0.0, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308, 1e-300, 12.0, 1.0])
sec_st = st.integers(-2 ** 31, 2 ** 31 - 1)
nsec_st = st.integers(0, 2 ** 32 - 1)
fields_st = st.sets(st.sampled_from(JOINT_FIELDS), min_size=1).map(
    lambda s: tuple(f for f in JOINT_FIELDS if f in s))


def _bits(values):
    """Doubles as their bit patterns (NaN == NaN, -0.0 != 0.0)."""
    return tuple(struct.pack('<d', v) for v in values)


def _same(a, b):
    return len(a) == len(b) and _bits(a) == _bits(b)


def _joint_state(names, frame_id, sec, nsec, position, velocity, effort):
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    return msg


def _refused_or(fn, *args):
    """Call ``fn``; return ('ok', result) or ('refused', reason); any other exception fails."""
    try:
        return 'ok', fn(*args)
    except InputRefused as exc:
        return 'refused', str(exc)


# --- JointCodec -------------------------------------------------------------------------------

@FAST
@given(channels=st.lists(names_st, max_size=6), fields=fields_st, sec=sec_st,
       nsec=nsec_st, data=st.data())
def test_joint_codec_round_trip(channels, fields, sec, nsec, data):
    codec = JointCodec(channels, fields)
    arrays = [data.draw(st.lists(floats_st, min_size=c, max_size=c)) for c in codec.counts]
    packed = codec.pack(sec, nsec, *arrays)
    got = codec.unpack(packed)
    assert got[:2] == (sec, nsec)
    assert all(_same(g, a) for g, a in zip(got[2:], arrays))
    # the independent reference: rclpy reads our bytes as the same message
    back = deserialize_message(packed, JointState)
    assert list(back.name) == list(channels) and back.header.frame_id == ''
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nsec)
    for f, a in zip(JOINT_FIELDS, arrays):
        assert _same(tuple(getattr(back, f)), a)
    assert read_stamp(packed) == (sec, nsec) == ClockCodec.unpack(packed)[:2]


@FAST
@given(names=st.lists(names_st, max_size=6), frame_id=names_st, sec=sec_st, nsec=nsec_st,
       position=st.lists(floats_st, max_size=7), velocity=st.lists(floats_st, max_size=7),
       effort=st.lists(floats_st, max_size=7),
       channels=st.sampled_from([('servo_valve',), VALVE_STATE_CHANNELS, ('valve',),
                                 B_HAT_CHANNELS, DETECTOR_STATE_CHANNELS, ()]))
def test_any_joint_state_from_rclpy_is_decoded_or_refused_by_name(
        names, frame_id, sec, nsec, position, velocity, effort, channels):
    msg = _joint_state(names, frame_id, sec, nsec, position, velocity, effort)
    data = serialize_message(msg)
    dec = decode_joint_state(data)
    assert dec[:4] == (sec, nsec, frame_id, names)
    assert all(_same(d, a) for d, a in zip(dec[4:], (position, velocity, effort)))
    for fields in (('position',), ('effort',), JOINT_FIELDS):
        codec = JointCodec(channels, fields)
        for got in (_refused_or(codec.unpack, data), _refused_or(codec.from_msg, msg)):
            if tuple(names) == tuple(channels):
                assert got[0] == 'ok'
                assert got[1][:2] == (sec, nsec)
                assert all(_same(g, a) for g, a in zip(got[1][2:], (position, velocity, effort)))
            else:
                assert got == ('refused', 'wrong names' if len(names) == len(channels)
                               else 'wrong length')


@FAST
@given(blob=st.binary(max_size=300), header=st.sampled_from([b'', b'\x00\x01\x00\x00',
                                                            b'\x00\x00\x00\x00']))
@example(blob=b'\x00' * 8 + b'\xff\xff\xff\xff', header=b'\x00\x01\x00\x00')
def test_random_bytes_are_decoded_or_refused(blob, header):
    data = header + blob
    for fn in (decode_joint_state, TimeReferenceCodec.unpack, ClockCodec.unpack, read_stamp,
               JointCodec(('servo_valve',), ('effort',)).unpack,
               JointCodec(VALVE_STATE_CHANNELS, JOINT_FIELDS).unpack,
               JointCodec((), ('position',)).unpack):
        kind, value = _refused_or(fn, data)
        if kind == 'refused':
            assert value in REASONS
        elif data[:2] != b'\x00\x01':
            pytest.fail(f'{fn.__qualname__} accepted bytes that are not little-endian CDR')


@FAST
@given(channels=st.lists(names_st, min_size=1, max_size=5), fields=fields_st, sec=sec_st,
       nsec=nsec_st, cut=st.integers(0, 10 ** 6), data=st.data())
def test_truncated_or_altered_joint_states_never_raise_anything_else(
        channels, fields, sec, nsec, cut, data):
    codec = JointCodec(channels, fields)
    arrays = [data.draw(st.lists(floats_st, min_size=c, max_size=c)) for c in codec.counts]
    packed = codec.pack(sec, nsec, *arrays)
    cut %= len(packed)
    kind, value = _refused_or(codec.unpack, packed[:cut])
    assert kind == 'refused' and value in REASONS  # a cut message is never a message
    kind, _ = _refused_or(decode_joint_state, packed[:cut])
    assert kind == 'refused'
    pos = data.draw(st.integers(0, len(packed) - 1))
    altered = bytearray(packed)
    altered[pos] ^= data.draw(st.integers(1, 255))
    kind, value = _refused_or(codec.unpack, bytes(altered))
    assert kind == 'ok' or value in REASONS
    if pos < 2:  # the encapsulation kind is not little-endian plain CDR any more
        assert kind == 'refused'


@FAST
@given(names=st.lists(names_st, max_size=4), position=st.lists(floats_st, max_size=6))
def test_from_msg_refuses_only_by_name(names, position):
    codec = JointCodec(('valve',), ('position',))
    kind, value = _refused_or(codec.from_msg, JointState(name=names, position=position))
    assert kind == 'ok' or value in ('wrong names', 'wrong length')
    assert (kind == 'ok') == (names == ['valve'])


# --- TimeReference and Clock ------------------------------------------------------------------

@FAST
@given(sec=sec_st, nsec=nsec_st, ref_sec=sec_st, ref_nsec=nsec_st, frame_id=names_st,
       source=names_st, cut=st.integers(0, 10 ** 6))
def test_time_reference_round_trip_and_truncation(sec, nsec, ref_sec, ref_nsec, frame_id, source,
                                                  cut):
    msg = TimeReference(source=source)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    msg.time_ref.sec, msg.time_ref.nanosec = ref_sec, ref_nsec
    data = serialize_message(msg)
    assert TimeReferenceCodec.unpack(data) == (sec, nsec, ref_sec, ref_nsec, source)
    if not frame_id:
        ours = TimeReferenceCodec(source).pack(sec, nsec, ref_sec, ref_nsec)
        assert TimeReferenceCodec.unpack(ours) == (sec, nsec, ref_sec, ref_nsec, source)
        back = deserialize_message(ours, TimeReference)
        assert (back.source, back.time_ref.sec, back.time_ref.nanosec) == (
            source, ref_sec, ref_nsec)
    end = 4 + 8 + 4 + len(frame_id.encode()) + 1
    end = (end + 3) // 4 * 4 + 8 + 4 + len(source.encode()) + 1  # the whole message
    cut %= end
    kind, value = _refused_or(TimeReferenceCodec.unpack, data[:cut])
    assert kind == 'refused' and value == MALFORMED


@FAST
@given(sec=sec_st, nsec=nsec_st, cut=st.integers(0, 11))
def test_clock_round_trip_and_truncation(sec, nsec, cut):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nsec
    for data in (serialize_message(msg), ClockCodec.pack(sec, nsec)):
        assert ClockCodec.unpack(data) == (sec, nsec)
        assert _refused_or(ClockCodec.unpack, data[:cut]) == ('refused', MALFORMED)


# --- signals.parse_* --------------------------------------------------------------------------

PARSERS = [
    (signals.parse_command, ('servo_valve',), 'effort'),
    (signals.parse_valve_lift, VALVE_STATE_CHANNELS, 'position'),
    (signals.parse_laser_lift, ('valve',), 'position'),
    (signals.parse_b_hat, B_HAT_CHANNELS, 'position'),
    (signals.parse_detector_state, DETECTOR_STATE_CHANNELS, 'position'),
    (signals.parse_ecu_desired, ECU_DESIRED_CHANNELS, 'position'),
]


def _plausible(parse, value):
    """Return True when ``value`` is in the documented range of what ``parse`` returns."""
    if parse is signals.parse_command:
        return 0.0 <= value <= signals.COMMAND_MAX_V
    if parse in (signals.parse_valve_lift, signals.parse_laser_lift):
        return signals.LIFT_RANGE_M[0] <= value <= signals.LIFT_RANGE_M[1]
    if parse is signals.parse_b_hat:
        return signals.B_HAT_RANGE[0] <= value <= signals.B_HAT_RANGE[1]
    if parse is signals.parse_detector_state:
        return value.count >= 0 and value.missed >= 0 and (
            math.isnan(value.elapsed_s) or 0.0 <= value.elapsed_s <= 10.0)
    values = tuple(value)
    return all(isinstance(x, int) and x >= 0 for x in values[1:7]) and math.isfinite(values[7])


#: Values a parser must take apart: counts, flags, ranges, non-finite, huge.
signal_value_st = floats_st | st.integers(-3, 200).map(float) | st.sampled_from(
    [0.5, 2.0 ** 53, 2.0 ** 53 + 2, 1e6, 1e5, 0.049, 0.051, -0.011, 12.000001])


@FAST
@given(which=st.integers(0, len(PARSERS) - 1), sec=sec_st, nsec=nsec_st, data=st.data())
def test_parsers_return_a_plausible_value_or_refuse(which, sec, nsec, data):
    parse, channels, fld = PARSERS[which]
    n = data.draw(st.sampled_from([len(channels), len(channels)]) | st.integers(0, 12))
    values = tuple(data.draw(st.lists(signal_value_st, min_size=n, max_size=n)))
    arrays = {f: () for f in JOINT_FIELDS}
    arrays[fld] = values
    other = data.draw(st.lists(floats_st, max_size=3))
    for f in JOINT_FIELDS:  # the arrays a parser does not read may hold anything
        if f != fld:
            arrays[f] = tuple(other)
    decoded = (sec, nsec, arrays['position'], arrays['velocity'], arrays['effort'])
    msg = JointState(name=list(channels), **{f: list(v) for f, v in arrays.items()})
    results = [_refused_or(parse, decoded), _refused_or(parse, msg)]
    assert results[0][0] == results[1][0]  # a tuple and a message are judged alike
    for kind, value in results:
        if kind == 'ok':
            assert n == len(channels) and all(math.isfinite(v) for v in values)
            assert _plausible(parse, value), value
    wrong = JointState(name=list(channels)[::-1] + ['extra'], **{f: list(v)
                                                                 for f, v in arrays.items()})
    assert _refused_or(parse, wrong)[0] == 'refused'


def test_parsers_raise_the_codec_exception():
    assert signals.InputRefused is InputRefused


# --- the CLI's argument handling --------------------------------------------------------------

@pytest.fixture(scope='module')
def cli_world(tmp_path_factory):
    """Return a directory holding a file, a directory, a good and a corrupt bag."""
    from test_cli_errors import _scramble, write_bag
    root = tmp_path_factory.mktemp('cli_world')
    (root / 'afile').write_text('x')
    (root / 'adir').mkdir()
    write_bag(root / 'goodbag', n=50)
    write_bag(root / 'badbag', n=50)
    _scramble(root / 'badbag', 0.3, 500)
    return root


class _FakeNode:
    def get_topic_names_and_types(self):
        return [('/ceva/valve/state', ['sensor_msgs/msg/JointState'])]

    def count_publishers(self, _topic):
        return 0

    def count_subscribers(self, _topic):
        return 0

    def get_publishers_info_by_topic(self, _topic):
        return []

    def get_fully_qualified_name(self):
        return '/_fake'

    def create_subscription(self, *a, **k):
        return object()

    def destroy_subscription(self, _sub):
        pass


class _FakeExecutor:
    def spin_once(self, timeout_sec=None):
        pass


@contextlib.contextmanager
def _fake_graph_node(_name):
    yield _FakeNode(), _FakeExecutor()


class _FakeRecorder:
    def __init__(self, *a, **k):
        import threading
        self.failed = threading.Event()
        self.failed.set()  # the recording loop ends at once
        self.counts, self.subscribed = {}, []

    def start(self):
        return self

    def stop(self):
        return {}


class _FakeRecorderProcess:
    def __init__(self, out_dir, *a, **k):
        self.out_dir = out_dir

    def start(self, timeout=30.0):
        Path(self.out_dir).mkdir(parents=True)
        return self

    def finish(self, timeout=20.0):
        return None


@contextlib.contextmanager
def _stubbed_back_ends(world):
    import ceva_ros.commands.calibrate as calibrate
    import ceva_ros.commands.experiment as experiment
    import ceva_ros.commands.export as export
    import ceva_ros.commands.plot as plot
    import ceva_ros.commands.topics as topics_cmd
    import ceva_ros.harness as harness
    from ceva_ros.recording import process, recorder
    from ceva_ros.recording.reading import open_any
    row = {'oil_temp_c': 40.0, 'snubber': True, 'peak_open_velocity_mps': 1.0,
           'peak_close_velocity_mps': -1.0, 'opening_time_ms': 5.0, 'closing_time_ms': 5.0,
           'landing_velocity_mps': 0.1, 'bounces': 0}

    def export_csv(bag, out, topics=None, progress=None, valve=None):
        open_any(bag).close()  # the bag checks are real
        return {}

    def plot_runs(bags, out, **_k):
        for b in bags:
            plot.load_run(b)
        return [{'cycles': [], 'missing': []} for _ in bags]

    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(world)
        mp.setattr(harness, 'run_graph', lambda *a, **k: {
            'cycles': [], 'summary': {'samples': 1}, 'timing': {}}, raising=False)
        mp.setattr(calibrate, 'calibration_rows', lambda params: [dict(row)])
        mp.setattr(calibrate, 'check_targets', lambda rows: [])
        mp.setattr(experiment, 'run_experiment', lambda *a, **k: {'rows': []})
        mp.setattr(experiment, 'run_experiments', lambda names, *a, **k: {
            n: {'rows': []} for n in names}, raising=False)
        mp.setattr(experiment, 'sweep_table', lambda rows: '')
        mp.setattr(experiment, 'engine_table', lambda data: '')
        mp.setattr(export, 'export_csv', export_csv)
        mp.setattr(plot, 'plot_runs', plot_runs)
        mp.setattr(topics_cmd, '_graph_node', _fake_graph_node)
        mp.setattr(topics_cmd, '_spin_until', lambda ex, timeout, done=lambda: False: done())
        mp.setattr(recorder, 'Recorder', _FakeRecorder)
        mp.setattr(process, 'RecorderProcess', _FakeRecorderProcess)
        yield


NUM = ['0', '1', '2', '3', '0.5', '40', '-3', '1000', '-1', 'nan', 'inf', '1e9', '1e400', 'x',
       '', '0x10']
INT = ['0', '1', '2', '3', '-1', '232', '233', '1e3', 'x', '']
NAMES = ['/ceva', 'ceva', 'a b', '/1a', '//', '/a/', '/ceva/x', '~', 'é', '/_hidden', '/', '']
PATHS = ['afile', 'afile/x', 'adir', 'adir/new', 'missing/deep/x', 'goodbag', 'badbag',
         'out.png', 'out.unknown', 'new_dir', '/proc/1/nope', '.', '']
FLAG = None

#: Per subcommand: (positional value lists, {option: values or FLAG}).
SUBCOMMANDS = {
    'run': ([], {
        '--oil-temp': NUM, '--ramp-to': NUM, '--ramp-s': NUM, '--rpm': NUM, '--cycles': INT,
        '--controller': ['paper-sensorless', 'improved', 'open-loop', 'x'],
        '--mode': ['realtime', 'lockstep', 'offline', 'x'], '--bus': FLAG,
        '--namespace': NAMES, '--domain-id': INT, '--settle': INT, '--record': PATHS,
        '--report': PATHS}),
    'calibrate': ([], {'--json': PATHS, '--profile': ['effective', 'as-printed', 'x']}),
    'experiment': ([['fig3', 'fig14', 'all', 'timing-sweep', 'nope']], {
        '--out': PATHS, '--fast': FLAG, '--quiet': FLAG, '--workers': INT,
        '--controller': ['improved', 'paper-sensorless-literal', 'x']}),
    'record': ([NAMES], {
        '-o': PATHS, '--output': PATHS, '-a': FLAG, '-e': ['(', '.*', 'valve'],
        '-x': ['(', '.*', '_'], '-s': ['mcap', 'sqlite3', 'x'], '--overwrite': FLAG,
        '--duration': NUM, '--flush-period': NUM, '--progress': NUM,
        '--include-hidden-topics': FLAG, '--report-flush': FLAG}),
    'bag': ([['info', 'repair', 'x'], PATHS], {'--force': FLAG, '--keep-original': FLAG}),
    'topics': ([], {'--window': NUM, '--discovery': NUM, '--wait-for': NAMES, '--json': FLAG,
                    '--include-hidden-topics': FLAG}),
    'echo': ([NAMES], {'--once': FLAG, '--count': INT, '--csv': FLAG, '--header': FLAG,
                       '--field': ['header.stamp', 'x', 'position.0', 'a..b', '[', ''],
                       '--timeout': NUM, '--duration': NUM}),
    'plot': ([PATHS], {'--out': PATHS, '--compare': PATHS, '--labels': ['a', 'a,b', '$x,$y', ''],
                       '--title': ['$', 'a $b$', 't'], '--max-cycles': INT}),
    'export': ([PATHS], {'--csv': PATHS, '--topic': NAMES, '--quiet': FLAG}),
    'status': ([], {'--namespace': NAMES, '--timeout': NUM, '--health': FLAG, '--period': NUM,
                    '--stale-periods': NUM}),
}


@st.composite
def _argv(draw, sub):
    positional, options = SUBCOMMANDS[sub]
    argv = [sub]
    for values in positional:
        if draw(st.integers(0, 9)):  # now and then a positional is left out
            argv.append(draw(st.sampled_from(values)))
    for opt in draw(st.lists(st.sampled_from(sorted(options)), max_size=5)):
        argv.append(opt)
        if options[opt] is not FLAG:
            argv.append(draw(st.sampled_from(options[opt]) | st.text(max_size=6)))
    if not draw(st.integers(0, 5)):  # noise: a random token somewhere
        noise = draw(st.text(max_size=6) | st.sampled_from(['-h', '--', '--nope', '-']))
        argv.insert(draw(st.integers(1, len(argv))), noise)
    return argv


@pytest.mark.parametrize('sub', sorted(SUBCOMMANDS))
def test_generated_arguments_never_escape_main(sub, cli_world, capfd):
    @CLI
    @given(argv=_argv(sub))
    def check(argv):
        if sub == 'bag' and 'repair' in argv:  # keep the shared bags as they are
            argv = [a if a not in ('goodbag', 'badbag') else 'adir' for a in argv]
        with _stubbed_back_ends(cli_world):
            rc = cli.main(list(argv))
        _, err = capfd.readouterr()
        assert rc in (0, 1, 2), (argv, rc, err)
        assert 'unexpected error' not in err and 'Traceback' not in err, (argv, err)
        for name in ('out.png', 'new_dir'):  # outputs of one example do not leak into others
            target = cli_world / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    check()


@FAST
@given(value=st.text(st.sampled_from('ab_/1 -~Z9é'), max_size=14))
def test_name_checks_agree_with_rcl(value):
    """The pure-Python namespace and topic checks refuse exactly what rcl refuses."""
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace
    absolute = value if value.startswith('/') else '/' + value
    for ours, theirs in ((checks.namespace, validate_namespace),
                         (checks.topic_name, validate_full_topic_name)):
        try:
            theirs(absolute)
            rcl_ok = bool(value)
        except Exception:
            rcl_ok = False
        try:
            assert ours('--x', value) == absolute
            ok = True
        except checks.UsageError:
            ok = False
        assert ok == rcl_ok, (ours.__name__, value)
