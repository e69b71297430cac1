"""
``ceva-bench topics`` and ``ceva-bench echo``: ``ros2 topic list -t / info / hz / echo`` here.

``topics`` lists every topic with its type, publisher and subscriber counts and the rate
measured over a short window; ``echo`` prints messages as YAML (``---`` between them, as
``ros2 topic echo``), one field with ``--field``, or CSV rows with ``--csv``.
"""

import contextlib
import sys
import time


@contextlib.contextmanager
def _graph_node(name):
    """Yield (node, executor) in a private context, torn down on exit."""
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    try:
        node = rclpy.create_node(name, context=context, start_parameter_services=False,
                                 enable_rosout=False)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=context)


def _spin_until(executor, timeout, done=lambda: False):
    """Spin until ``done()`` or ``timeout`` seconds; return ``done()``."""
    deadline = time.monotonic() + timeout
    while not done():
        left = deadline - time.monotonic()
        if left <= 0:
            return done()
        executor.spin_once(timeout_sec=min(left, 0.05))
    return True


def _own(name):
    return name.startswith('/_ceva_bench')


def _hidden(name):
    return any(p.startswith('_') for p in name.split('/') if p)


def run_topics(args, out=None):
    """List topics with type, publishers, subscribers and measured rate."""
    out = out or sys.stdout
    from ceva_ros import checks
    try:
        checks.number('--window', args.window, low=0.0, high=3600.0)
        checks.number('--discovery', args.discovery, low=0.0, high=3600.0)
        wait_for = [checks.topic_name('--wait-for', w) for w in (args.wait_for or [])]
    except checks.ArgumentRefused as exc:
        return checks.refuse('ceva-bench topics', exc)
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ceva_ros.recording.bagio import message_class
    with _graph_node('_ceva_bench_topics') as (node, executor):
        def discovered():
            if not wait_for:
                return False
            names = {n for n, _ in node.get_topic_names_and_types()}
            return all(w in names and node.count_publishers(w) > 0 for w in wait_for)
        _spin_until(executor, args.discovery, discovered)
        rows = []
        for name, types in sorted(node.get_topic_names_and_types()):
            if _hidden(name) and not args.include_hidden:
                continue
            rows.append([name, ', '.join(types), node.count_publishers(name),
                         node.count_subscribers(name), None])
        stamps = {}
        subs = []
        if args.window > 0:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
            for row in rows:
                name, types = row[0], row[1].split(', ')
                if row[2] == 0 or len(types) != 1:
                    continue
                try:
                    cls = message_class(types[0])
                except (ImportError, AttributeError, ValueError):
                    continue
                stamps[name] = []
                subs.append(node.create_subscription(
                    cls, name, lambda _d, s=stamps[name]: s.append(time.monotonic()), qos,
                    raw=True))
            # Wait (bounded) for the first message on each measured topic, then the window.
            _spin_until(executor, min(args.discovery, 1.0),
                        lambda: all(stamps[n] for n in stamps))
            for s in stamps.values():
                s.clear()
            _spin_until(executor, args.window)
            for sub in subs:
                node.destroy_subscription(sub)
        for row in rows:
            s = stamps.get(row[0])
            if s and len(s) >= 2 and s[-1] > s[0]:
                row[4] = (len(s) - 1) / (s[-1] - s[0])
    if args.json:
        import json
        json.dump([{'topic': r[0], 'type': r[1], 'publishers': r[2], 'subscribers': r[3],
                    'rate_hz': r[4]} for r in rows], out, indent=2)
        out.write('\n')
        return 0
    width_n = max([len(r[0]) for r in rows] + [5])
    width_t = max([len(r[1]) for r in rows] + [4])
    out.write(f'{"TOPIC":<{width_n}}  {"TYPE":<{width_t}}  PUBS  SUBS  RATE (Hz)\n')
    for name, types, pubs, subs_n, rate in rows:
        rate_text = '-' if rate is None else f'{rate:.1f}'
        out.write(f'{name:<{width_n}}  {types:<{width_t}}  {pubs:>4}  {subs_n:>4}  '
                  f'{rate_text:>9}\n')
    return 0


def run_echo(args, out=None):
    """Print messages of one topic as YAML (or one field, or CSV rows)."""
    out = out or sys.stdout
    from ceva_ros import checks
    prog = 'ceva-bench echo'
    try:
        topic = checks.topic_name('TOPIC', args.topic)
        checks.number('--count', args.count, low=0)
        checks.number('--timeout', args.timeout, low=0.0, high=1e6)
        checks.number('--duration', args.duration, low=0.0, high=1e9)
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    from rclpy.serialization import deserialize_message
    from ceva_ros.recording.bagio import message_class
    from ceva_ros.recording.msgconv import (
        csv_cell, flatten, get_field, msg_to_dict, select_joints, to_yaml)
    from ceva_ros.recording.recorder import subscription_qos
    limit = 1 if args.once else args.count
    state = {'n': 0, 'error': None, 'header_done': not args.header}
    with _graph_node('_ceva_bench_echo') as (node, executor):
        if not _spin_until(executor, args.timeout,
                           lambda: node.count_publishers(topic) > 0):
            print(f'{prog}: error: no publisher on {topic} after {args.timeout:g} s',
                  file=sys.stderr)
            return 1
        infos = node.get_publishers_info_by_topic(topic)
        msgtype = infos[0].topic_type
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            print(f'{prog}: error: {topic}: cannot load type {msgtype}: {exc}', file=sys.stderr)
            return 1
        qos = subscription_qos([i.qos_profile for i in infos], depth=100)

        def on_message(raw):
            if state['error'] or (limit and state['n'] >= limit):
                return
            try:
                msg = deserialize_message(raw, cls)
            except Exception:  # bytes that are not a message of the type: say so, stop
                state['error'] = (f'{topic}: a message of {len(raw)} bytes cannot be decoded '
                                  f'as {msgtype} (corrupt bytes or another type)')
                return
            data = msg_to_dict(msg)
            if args.valve:
                try:
                    data = select_joints(data, args.valve)
                except KeyError as exc:
                    state['error'] = f'--valve {args.valve}: {topic}: {exc.args[0]}'
                    return
            if args.field:
                try:
                    data = get_field(data, args.field)
                except KeyError as exc:
                    state['error'] = f'--field {args.field}: {exc.args[0]}'
                    return
            if args.csv:
                cols = flatten(data, '' if not args.field else args.field)
                if not state['header_done']:
                    out.write(','.join(c for c, _ in cols) + '\n')
                    state['header_done'] = True
                out.write(','.join(csv_cell(v) for _, v in cols) + '\n')
            else:
                out.write(to_yaml(data))
                out.write('---\n')
            out.flush()
            state['n'] += 1

        node.create_subscription(cls, topic, on_message, qos, raw=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        try:
            while not state['error'] and not (limit and state['n'] >= limit):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                executor.spin_once(timeout_sec=0.05)
        except KeyboardInterrupt:
            pass
    if state['error']:
        print(f'{prog}: error: {state["error"]}', file=sys.stderr)
        return 1
    return 0


def add_parser(sub):
    """Register ``topics`` and ``echo``."""
    p = sub.add_parser('topics', help='list topics: type, publishers, subscribers, rate')
    p.add_argument('--window', type=float, default=1.0,
                   help='seconds over which rates are measured (0: no rates)')
    p.add_argument('--discovery', type=float, default=2.0,
                   help='seconds to wait for discovery (ends early once --wait-for topics are '
                        'seen)')
    p.add_argument('--wait-for', action='append', metavar='TOPIC',
                   help='end discovery as soon as this topic has a publisher (repeatable)')
    p.add_argument('--include-hidden-topics', dest='include_hidden', action='store_true')
    p.add_argument('--json', action='store_true', help='print JSON instead of a table')
    p.set_defaults(func=run_topics)

    e = sub.add_parser('echo', help='print messages of a topic (YAML, a field, or CSV)')
    e.add_argument('topic')
    e.add_argument('--once', action='store_true', help='print one message and exit')
    e.add_argument('--count', type=int, default=0, help='exit after this many messages')
    e.add_argument('--field', help='print only this field (dotted, e.g. header.stamp)')
    e.add_argument('--valve', metavar='VALVE',
                   help="an engine signal: only this valve's joints (e.g. cyl2_intake1; "
                        'docs/engine.md)')
    e.add_argument('--csv', action='store_true', help='print comma-separated rows')
    e.add_argument('--header', action='store_true', help='with --csv: a first row of names')
    e.add_argument('--timeout', type=float, default=10.0,
                   help='seconds to wait for a publisher before giving up')
    e.add_argument('--duration', type=float, default=None, help='exit after this many seconds')
    e.set_defaults(func=run_echo)
