"""
``ceva-bench status``: every node of a running bench at a glance (level, rate, faults).

Listens to ``/diagnostics`` (or, with ``--health``, to the ``health_monitor``'s aggregated
``/ceva/health``) and prints one line per node: level (OK, WARN, ERROR, STALE), achieved rate,
skipped samples, active faults and the node's message; then one summary line per bench
namespace. The nodes that publish ``/diagnostics`` are discovered, so listening ends as soon as
each of them has reported (at most ``--timeout`` seconds); one that never reports is STALE.
Exit status 0 when every node is OK or WARN, 1 when a node is at ERROR or STALE or no node
answered within the timeout. ``--watch`` prints the view again every ``--period`` seconds
until interrupted (``--views N``: N times), a node whose diagnostics stop turning STALE.
"""

import sys
import time

from ceva_ros.health import (
    ERROR, format_header, format_line, HealthAggregator, level_name, namespace_of, NODES_KEY)

DIAGNOSTICS_TOPIC = '/diagnostics'
HEALTH_TOPIC = '/ceva/health'
#: After every discovered node reported, listen this much longer for late-discovered ones.
SETTLE_S = 0.5


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('status', help='level, rate and faults of every node of a running bench',
                       description='One line per node of a running bench from /diagnostics '
                                   '(or /ceva/health); exit 1 when a node is at ERROR or '
                                   'STALE, or no node answered.')
    p.add_argument('--namespace', default=None,
                   help='only the nodes of this bench namespace (default: every node)')
    p.add_argument('--timeout', type=float, default=5.0, metavar='S',
                   help='seconds to wait for the nodes to report (default 5)')
    p.add_argument('--watch', action='store_true',
                   help='print the view again every --period seconds until interrupted')
    p.add_argument('--period', type=float, default=1.0, metavar='S',
                   help='with --watch: seconds between views (default 1)')
    p.add_argument('--views', type=int, default=0, metavar='N',
                   help='with --watch: stop after N views (default: until interrupted)')
    p.add_argument('--health', action='store_true',
                   help=f"read the health_monitor's {HEALTH_TOPIC} instead of /diagnostics")
    p.add_argument('--stale-periods', type=float, default=3.0, metavar='N',
                   help='a node is STALE after N of its reporting periods without diagnostics')
    p.set_defaults(func=run)


def _check(args):
    from ceva_ros import checks
    if args.namespace is not None:
        args.namespace = checks.namespace('--namespace', args.namespace)
    checks.number('--timeout', args.timeout, low=0.0, low_open=True, high=1e6)
    checks.number('--period', args.period, low=0.0, low_open=True, high=3600.0)
    checks.number('--views', args.views, low=0)
    checks.number('--stale-periods', args.stale_periods, low=0.0, low_open=True, high=1e6)


def _publishers(node, topic, aggregator):
    """Return the FQNs (and namespaces) of the publishers of ``topic`` the view expects."""
    own = node.get_fully_qualified_name()
    found = {}
    for info in node.get_publishers_info_by_topic(topic):
        ns = info.node_namespace or '/'
        fqn = (ns.rstrip('/') + '/' + info.node_name) if info.node_name else ''
        if fqn and fqn != own and aggregator.wants(namespace_of(fqn, ns)):
            found[fqn] = ns
    return found


def print_view(aggregator, now, out):
    """Print the node lines and the namespace summaries; return the exit status of the view."""
    nodes = aggregator.nodes(now)
    if not nodes:
        return None
    width = max([len(n.name) for n in nodes] + [4])
    out.write(format_header(width) + '\n')
    for n in nodes:
        out.write(format_line(n, width) + '\n')
    for ns in aggregator.namespaces(now):
        out.write(f'{ns.namespace}: {level_name(ns.level)} ({ns.message})\n')
    out.flush()
    return 1 if max(n.level for n in nodes) >= ERROR else 0


def run(args, out=None, clock=None) -> int:
    """
    Listen, aggregate, print; return 0 (all OK / WARN) or 1 (ERROR, STALE, no answer).

    ``clock`` (seconds of a monotonic clock; default ``time.monotonic``) stamps each arrival and
    each view, so it is the clock a node's staleness is judged on; the listening, its
    ``--timeout`` and ``--period`` run on the system's monotonic clock.
    """
    from ceva_ros import checks
    prog = 'ceva-bench status'
    out = out or sys.stdout
    clock = clock or time.monotonic
    try:
        _check(args)
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from ceva_ros.commands.topics import _graph_node, _spin_until
    topic = HEALTH_TOPIC if args.health else DIAGNOSTICS_TOPIC
    aggregator = HealthAggregator(stale_periods=args.stale_periods, namespace=args.namespace)
    if args.health:  # the monitor's view is latched: a late subscriber gets the last one
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    else:  # best effort matches every publisher, reliable or not
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    arrivals = []

    def on_array(msg):
        now = clock()
        statuses = [st for st in msg.status
                    if not any(kv.key == NODES_KEY for kv in st.values)] if args.health else (
            msg.status)
        if aggregator.update_array(statuses, now):
            arrivals.append(now)

    with _graph_node('_ceva_bench_status') as (node, executor):
        node.create_subscription(DiagnosticArray, topic, on_array, qos)
        start = time.monotonic()
        state = {'settled_at': None}

        def everyone_reported():
            if not arrivals:
                return False
            if args.health:
                return True
            expected = _publishers(node, topic, aggregator)
            known = {n.name for n in aggregator.nodes(clock())}
            if not set(expected) <= known:
                state['settled_at'] = None
                return False
            if state['settled_at'] is None:
                state['settled_at'] = time.monotonic()
            return time.monotonic() - state['settled_at'] >= SETTLE_S

        _spin_until(executor, args.timeout, everyone_reported)
        views = 0
        rc = 1
        while True:
            now = clock()
            if not args.health:
                for fqn, ns in _publishers(node, topic, aggregator).items():
                    aggregator.expect(fqn, now, ns)
            view = print_view(aggregator, now, out)
            if view is None:
                where = f' in namespace {args.namespace}' if args.namespace else ''
                print(f'{prog}: error: no node answered on {topic}{where} within '
                      f'{time.monotonic() - start:.1f} s', file=sys.stderr)
            rc = 1 if view is None else view
            views += 1
            if not args.watch or (args.views and views >= args.views):
                return rc
            _spin_until(executor, args.period)
            out.write('\n')
