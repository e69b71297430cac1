"""
A live view of a run for Foxglove: the run's own sample records, served over a WebSocket.

:class:`LiveView` starts a Foxglove WebSocket server (``foxglove-sdk``, an optional dependency;
on ``127.0.0.1`` only) and advertises one JSON channel (with its JSON schema) per signal an
engineer watches: the valve's true lift and the laser's, the servo command, the open and close
detectors' contacts and measurements, K and b_hat, the ECU's desired events, the oil
temperature. :meth:`LiveView.feed` takes what the run recorded since its last call and logs it:
the in-process group's :class:`~ceva_ros.ros.samplelog.SampleLog` lists (layout ``one``) or the
harness's :class:`~ceva_ros.ros.samplelog.LogReader` (group processes), so that no DDS reader and
no process is added to the graph. :meth:`ceva_ros.harness.Graph.run` calls it from the loop that
waits for the run (``live=``): between samples in-process, as the logs are read otherwise.

Each message carries ``k`` (the wire sample index), ``t`` (s since the run's first sample) and
the signal's channels by name (units and meanings in the schema, from
:mod:`ceva_ros.ros.topics`; a NaN is ``null``). Its log time is the sample's stamp ``k * Ts``
in ns: simulated time in lockstep, the wall-clock grid in real time. How much of each signal
goes out (:data:`VIEWS`): every sample (lift, ``every=N``: every N-th), the samples where a
value changes and the one before (a step), and every :data:`HOLD_SAMPLES` samples otherwise
(command, contacts, K, b_hat, the schedule: every change of K or b_hat appears), one sample in
:data:`SLOW_SAMPLES` (oil temperature), or one message per event. A channel no client
subscribes to costs no formatting. In real time in-process, a feed stops ``MARGIN_NS`` before
the group's next sample is due and goes on at the next call, so the sample loop never waits.
"""

from operator import itemgetter
import time
from typing import Any, Dict, List, Optional, Tuple

from ceva_ros.ros import topics

#: The only address the server binds to.
HOST = '127.0.0.1'

#: While live, a group process writes a chunk of its sample log every this many samples.
LIVE_FLUSH_SAMPLES = 20

#: Step signals: a sample goes out at least this often (samples) while nothing changes.
HOLD_SAMPLES = 100

#: Slow signals (oil temperature): one sample in this many.
SLOW_SAMPLES = 100

#: Real time in-process: a feed stops this long (ns) before the next sample is due.
MARGIN_NS = 400_000

#: Messages a slow client may have queued before the oldest are dropped.
BACKLOG = 200_000

#: What is served: (topic below the namespace, wire key, channels, policy, description).
#: Policies: ``every`` (every sample, or every N-th), ``steps`` (on change, see the module
#: docstring), ``slow`` (one in :data:`SLOW_SAMPLES`).
VIEWS = (
    ('valve/state', 'valve_state',
     ('lift', 'velocity', 'seated', 'full_open', 'landing_velocity'), 'every',
     'the real valve (truth)'),
    ('laser/lift', 'laser_lift', ('lift',), 'every', "the laser sensor's measured lift"),
    ('servo/command', 'servo_command', ('command_v',), 'steps', 'the servo valve command'),
    ('open_detector/state', 'open_detector_state', ('contact', 'elapsed_s', 'count', 'missed'),
     'steps', 'the opening time detector'),
    ('close_detector/state', 'close_detector_state', ('contact', 'elapsed_s', 'count', 'missed'),
     'steps', 'the closing time detector'),
    ('controller/status', 'controller_status',
     ('K', 'k_open', 'k_close', 'e_timing_open_s', 'e_timing_close_s', 'event_error_open_s',
      'event_error_close_s', 'saturated', 'rpm_limited'), 'steps',
     'the valve timing controller (K, advances, E_timing)'),
    ('identifier/b_hat', 'b_hat', ('b_hat', 'adapting'), 'steps', 'the identified damping'),
    ('ecu/desired', 'ecu_desired',
     ('cycle_index', 'open_command_sample', 'close_command_sample', 'desired_open_sample',
      'desired_close_sample', 'rpm'), 'steps',
     "the ECU's schedule: desired command edges and events (``*_s``: s since the run's "
     'first sample)'),
    ('oil/temperature', 'valve_state', ('oil_temp_c',), 'slow', 'the oil temperature'),
)

#: Event channels: (topic below the namespace, wire key, description).
EVENTS = (
    ('open_detector/event', 'open_detector_state',
     'a completed opening measurement: elapsed_s = command edge -> detected edge (eq 15)'),
    ('close_detector/event', 'close_detector_state',
     'a completed closing measurement: elapsed_s = command edge -> detected edge (eq 15)'),
    ('valve/events', 'valve_state',
     "the plant's events: kind full_lift or seat, time_s since the run's first sample, "
     'landing_velocity (m/s, seat)'),
)


def available() -> Optional[str]:
    """Return None when ``foxglove-sdk`` imports, else how to install it (one line)."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return ('needs foxglove-sdk, an optional dependency: .venv/bin/pip install '
                'foxglove-sdk==0.30.3')
    return None


def _num(x: float) -> str:
    """Return a JSON number that reads back as ``x`` exactly (``null`` for NaN and inf)."""
    return repr(float(x)) if x - x == 0.0 else 'null'


def _schema(title: str, text: str, props: Dict[str, Dict[str, Any]]) -> Dict[str, Any]:
    base = {'k': {'type': 'integer', 'description': 'wire sample index (stamp / Ts)'},
            't': {'type': 'number', 'description': "s since the run's first sample"}}
    return {'type': 'object', 'title': title, 'description': text,
            'properties': dict(base, **props)}


class _View:
    """One served signal: which channels, how often, the message template."""

    def __init__(self, fg, context, namespace: str, name: str, key: str,
                 names: Tuple[str, ...], policy: str, text: str, every: int):
        layout = topics.topic(key).layout
        chans = [layout.channel(n) for n in names]
        self.get = _getter([layout.at(c.name) for c in chans])
        self.policy = policy
        self.every = every if policy == 'every' else SLOW_SAMPLES
        props = {c.name: {'type': ['number', 'null'], 'description': f'{c.description} '
                          f'[{c.unit}]'} for c in chans}
        extra = [n for n in names if n.endswith('_sample')]
        self.to_s = [names.index(n) for n in extra]
        for n in extra:
            props[n[:-len('_sample')] + '_s'] = {
                'type': 'number',
                'description': layout.channel(n).description + ", in s since the run's first "
                                                               'sample'}
        keys = list(names) + [n[:-len('_sample')] + '_s' for n in extra]
        self.template = '{"k":%d,"t":%s,' + ','.join(f'"{n}":%s' for n in keys) + '}'
        topic = f'{namespace}/{name}'
        self.channel = fg.Channel(topic, schema=_schema(topic, text, props), context=context)
        self.log = self.channel.base.log
        self.prev: Optional[tuple] = None  # (k, stamp, values) of the sample before
        self.last_k: Optional[int] = None  # the last sample that went out
        self.sent = 0

    def emit(self, k: int, stamp: int, values: tuple, t0: int, ts: float) -> None:
        args = (k, _num((k - t0) * ts), *map(_num, values),
                *[_num((values[i] - t0) * ts) for i in self.to_s])
        self.log((self.template % args).encode(), stamp)
        self.last_k = k
        self.sent += 1

    def take(self, k: int, stamp: int, sample: tuple, k0: int, ts: float) -> None:
        if self.policy != 'steps':
            if not (k - k0) % self.every:
                self.emit(k, stamp, self.get(sample), k0, ts)
            return
        values = self.get(sample)
        prev = self.prev
        self.prev = (k, stamp, values)
        if prev is not None and k - self.last_k < HOLD_SAMPLES and _same(values, prev[2]):
            return
        if prev is not None and self.last_k != prev[0]:
            self.emit(prev[0], prev[1], prev[2], k0, ts)  # the step's corner
        self.emit(k, stamp, values, k0, ts)

    def idle(self) -> None:
        """No client subscribes: start afresh when one does."""
        self.prev = None
        self.last_k = None


def _getter(where: List[Tuple[int, int]]):
    """Return a function of a sample ``(position, velocity, effort)``: the values at ``where``."""
    arrays = {a for a, _ in where}
    if len(arrays) == 1:
        a = where[0][0]
        if len(where) == 1:
            i = where[0][1]
            return lambda sample: (sample[a][i],)
        get = itemgetter(*[i for _, i in where])
        return lambda sample: get(sample[a])
    return lambda sample: tuple(sample[a][i] for a, i in where)


def _same(a: tuple, b: tuple) -> bool:
    return a == b or all(x == y or (x != x and y != y) for x, y in zip(a, b))


class _Events:
    """One event channel: detector measurements or the plant's full-lift and seat events."""

    def __init__(self, fg, context, namespace: str, name: str, key: str, text: str):
        layout = topics.topic(key).layout
        self.plant = key == 'valve_state'
        if self.plant:
            names = ('full_lift_time', 'seat_time', 'impact_velocity')
            props = {'kind': {'type': 'string', 'description': 'full_lift or seat'},
                     'time_s': {'type': 'number',
                                'description': "the event's time, s since the run's first "
                                               'sample'},
                     'landing_velocity': {'type': ['number', 'null'],
                                          'description': 'seat impact speed [m/s]'}}
        else:
            names = ('event', 'elapsed_s', 'count', 'contact')
            props = {n: {'type': ['number', 'null'],
                         'description': f'{layout.channel(n).description} '
                                        f'[{layout.channel(n).unit}]'} for n in names[1:]}
        self.get = _getter([layout.at(n) for n in names])
        topic = f'{namespace}/{name}'
        self.channel = fg.Channel(topic, schema=_schema(topic, text, props), context=context)
        self.sent = 0

    def idle(self) -> None:
        """No client subscribes: nothing to keep."""

    def take(self, k: int, stamp: int, sample: tuple, k0: int, ts: float) -> None:
        v = self.get(sample)
        if self.plant:
            if v[0] < 0.0 and v[1] < 0.0:
                return
            start = (k - k0) * ts - ts
            for kind, dt, land in (('full_lift', v[0], None), ('seat', v[1], v[2])):
                if dt >= 0.0:
                    self._log('{"k":%d,"t":%s,"kind":"%s","time_s":%s,"landing_velocity":%s}'
                              % (k, _num((k - k0) * ts), kind, _num(start + dt),
                                 'null' if land is None else _num(land)), stamp)
        elif v[0] > 0.5:
            self._log('{"k":%d,"t":%s,"elapsed_s":%s,"count":%s,"contact":%s}'
                      % (k, _num((k - k0) * ts), _num(v[1]), _num(v[2]), _num(v[3])), stamp)

    def _log(self, text: str, stamp: int) -> None:
        self.channel.base.log(text.encode(), stamp)
        self.sent += 1


class LiveView:
    """
    A Foxglove WebSocket server fed with a run's sample records (see the module docstring).

    ``port``: 1-65535 (0: any free port, :attr:`port` says which); the server binds to
    :data:`HOST` only and starts at once (``RuntimeError`` when the port is taken). ``every``:
    every N-th sample of the lift signals. ``namespace``: the run's, as topic prefix. Use as a
    context manager or :meth:`close` it.
    """

    def __init__(self, port: int, namespace: str = '/ceva', every: int = 1):
        import foxglove
        if not 0 <= int(port) <= 65535:
            raise ValueError(f'port {port}: not a port (1-65535)')
        if int(every) < 1:
            raise ValueError(f'every {every}: must be at least 1')
        self.context = foxglove.Context()
        ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
        self.server = foxglove.start_server(name='ceva_ros', host=HOST, port=int(port),
                                            context=self.context, message_backlog_size=BACKLOG)
        self.port = self.server.port
        self.views: List[Any] = [_View(foxglove, self.context, ns, name, key, names, policy,
                                       text, int(every))
                                 for name, key, names, policy, text in VIEWS]
        self.views += [_Events(foxglove, self.context, ns, name, key, text)
                       for name, key, text in EVENTS]
        self._by_key: Dict[str, list] = {}
        for v, (_, key, *_rest) in zip(self.views, VIEWS + EVENTS):
            self._by_key.setdefault(key, []).append(v)
        self._src: Dict[str, Tuple[list, bool]] = {}
        self._pos: Dict[str, int] = {}
        self._last: Dict[str, int] = {}
        self._codecs: Dict[str, Any] = {}
        self.samples = 0  # samples taken (every key counted)

    @property
    def url(self) -> str:
        """Return the ws:// URL a Foxglove client connects to."""
        return f'ws://{HOST}:{self.port}'

    def topics(self) -> List[str]:
        """Return the served topics."""
        return [v.channel.topic() for v in self.views]

    def __enter__(self) -> 'LiveView':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the server (the clients are disconnected)."""
        if self.server is not None:
            self.server.stop()
            self.server = None

    @staticmethod
    def group_params() -> Dict[str, Any]:
        """Return the group parameters a live run gives its processes (chunks more often)."""
        return {'sample_log_flush_samples': LIVE_FLUSH_SAMPLES}

    def _source(self, graph, key: str) -> Optional[Tuple[list, bool]]:
        """Return the list holding ``key``'s samples (and whether they are raw CDR), once found."""
        src = self._src.get(key)
        if src is not None:
            return src
        own = graph.group.sample_log if graph.group is not None else None
        found = None
        for logs in (own, graph.logs):
            if logs is not None and logs.outputs.get(key):
                found = (logs.outputs[key], False)
                break
        if found is None:
            for logs in (own, graph.logs):
                if logs is not None and logs.inputs.get(key):
                    found = (logs.inputs[key], True)
                    break
        if found is not None:
            self._src[key] = found
            self._pos[key] = 0
        return found

    def _deadline(self, graph) -> Optional[int]:
        """Real time in-process: the wall time (ns) by which a feed gives the loop back."""
        group = graph.group
        if group is None or graph.lockstep or group.clock is None or group.clock.done:
            return None
        k = group.clock.k
        if k is None:
            return None
        return (k + 1) * int(round(graph.ts * 1e9)) - MARGIN_NS

    def feed(self, graph) -> int:
        """Log what ``graph`` (a running :class:`~ceva_ros.harness.Graph`) recorded since."""
        if self.server is None or graph.logs is None:
            return 0
        deadline = self._deadline(graph)
        ts = graph.ts
        ts_ns = int(round(ts * 1e9))
        half = ts_ns // 2
        k0 = graph.k0 or 0
        n = 0
        for key, views in self._by_key.items():
            src = self._source(graph, key)
            if src is None:
                continue
            items, raw = src
            pos = self._pos[key]
            end = len(items)
            last = self._last.get(key)
            live = []
            for v in views:
                if v.channel.has_sinks():
                    live.append(v)
                else:
                    v.idle()
            if not live:  # no client subscribes: skip to the newest sample
                self._pos[key] = end
                if end > pos:
                    item = self._decode(key, items[-1]) if raw else items[-1]
                    if item is not None:
                        stamp = item[0] * 1_000_000_000 + item[1]
                        self._last[key] = max(last or 0, (stamp + half) // ts_ns)
                continue
            views = live
            while pos < end:
                if deadline is not None and not (pos - self._pos[key]) % 16 \
                        and time.time_ns() >= deadline:
                    break
                item = items[pos]
                pos += 1
                if raw:
                    item = self._decode(key, item)
                    if item is None:
                        continue
                stamp = item[0] * 1_000_000_000 + item[1]
                k = (stamp + half) // ts_ns
                if last is not None and k <= last:
                    continue
                last = k
                sample = item[2:]
                for v in views:
                    v.take(k, stamp, sample, k0, ts)
                n += 1
            self._pos[key] = pos
            if last is not None:
                self._last[key] = last
        self.samples += n
        return n

    def _decode(self, key: str, data) -> Optional[tuple]:
        codec = self._codecs.get(key)
        if codec is None:
            from ceva_ros.ros.codec import JointCodec
            t = topics.topic(key)
            codec = self._codecs[key] = JointCodec(t.channels, t.layout.fields)
        try:
            sec, nsec, pos, vel, eff = codec.unpack(data)
        except Exception:  # refused or malformed: not a sample of this signal
            return None
        return sec, nsec, tuple(pos), tuple(vel), tuple(eff)

    def sent(self) -> Dict[str, int]:
        """Return the messages that went out per topic."""
        return {v.channel.topic(): v.sent for v in self.views}
