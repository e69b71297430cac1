"""
``ceva-bench param list|get|set NODE [NAME [VALUE]]``: a running node's parameters.

What ``ros2 param list/get/set`` does, through the node's own parameter services (so the venv
needs no ``ros2`` CLI): ``list`` prints every parameter with its value, unit and range (its
descriptor); ``get`` one value; ``set`` changes one at run time (YAML value, as ``-p``). The
node checks the value against its spec: a value out of range, a read-only parameter or an
unknown name is refused with the node's reason, exit 1. ``NODE`` is a node name of the bench
(``timing_controller``; in ``--namespace``, default ``/ceva``) or a fully qualified name.
"""

import sys

#: Seconds to wait for the node's parameter services (and each answer).
DEFAULT_TIMEOUT_S = 5.0


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('param', help="list, get or set a running node's parameters",
                       description="A running bench node's parameters through its parameter "
                                   'services (as ros2 param list/get/set).')
    p.add_argument('verb', choices=('list', 'get', 'set'))
    p.add_argument('node', help='node name (in --namespace) or fully qualified name')
    p.add_argument('name', nargs='?', help='parameter name (get, set)')
    p.add_argument('value', nargs='?', help='new value, YAML (set)')
    p.add_argument('--namespace', default='/ceva', help='bench namespace (default /ceva)')
    p.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT_S, metavar='S',
                   help='seconds to wait for the node (default 5)')
    p.set_defaults(func=run)


def _value_of(pv):
    """Return the Python value of a ``rcl_interfaces/ParameterValue``."""
    from rclpy.parameter import parameter_value_to_python
    return parameter_value_to_python(pv)


def _call(node, executor, future, timeout_s, what):
    from ceva_ros.commands.topics import _spin_until
    _spin_until(executor, timeout_s, future.done)
    if not future.done():
        raise TimeoutError(f'{what}: no answer in {timeout_s:g} s')
    return future.result()


def run(args, out=None) -> int:
    """Run ``ceva-bench param``."""
    from ceva_ros import checks
    prog = 'ceva-bench param'
    out = out or sys.stdout
    try:
        args.namespace = checks.namespace('--namespace', args.namespace)
        checks.number('--timeout', args.timeout, low=0.0, low_open=True, high=1e6)
        if args.verb in ('get', 'set') and not args.name:
            raise checks.UsageError(f'{args.verb}: give the parameter NAME')
        if args.verb == 'set' and args.value is None:
            raise checks.UsageError('set: give the parameter NAME and VALUE')
        if args.verb == 'list' and args.name:
            raise checks.UsageError('list: takes no parameter NAME')
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    target = args.node if args.node.startswith('/') else \
        f'{args.namespace.rstrip("/")}/{args.node}'
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from ceva_ros.commands.topics import _graph_node, _spin_until
    from ceva_ros.nodes.paramcheck import parse_value
    with _graph_node('_ceva_bench_param') as (node, executor):
        client = AsyncParameterClient(node, target)
        _spin_until(executor, args.timeout, client.services_are_ready)
        if not client.services_are_ready():
            print(f'{prog}: error: no node {target} answers (is the bench running, in this '
                  'ROS_DOMAIN_ID and namespace?)', file=sys.stderr)
            return 1
        try:
            if args.verb == 'list':
                names = sorted(_call(node, executor, client.list_parameters(), args.timeout,
                                     'list_parameters').result.names)
                described = _call(node, executor, client.describe_parameters(names),
                                  args.timeout, 'describe_parameters').descriptors
                values = _call(node, executor, client.get_parameters(names), args.timeout,
                               'get_parameters').values
                for name, d, v in zip(names, described, values):
                    ro = ' (read-only)' if d.read_only else ''
                    text = f' -- {d.description}' if d.description else ''
                    out.write(f'{name} = {_value_of(v)!r}{ro}{text}\n')
                return 0
            if args.verb == 'get':
                res = _call(node, executor, client.get_parameters([args.name]), args.timeout,
                            'get_parameters')
                if not res.values or res.values[0].type == 0:
                    print(f'{prog}: error: {target} has no parameter {args.name}',
                          file=sys.stderr)
                    return 1
                out.write(f'{_value_of(res.values[0])!r}\n')
                return 0
            value = parse_value(args.value)
            res = _call(node, executor,
                        client.set_parameters([Parameter(args.name, value=value)]),
                        args.timeout, 'set_parameters')
            r = res.results[0]
            if not r.successful:
                reason = ' '.join((r.reason or 'refused').split())
                print(f'{prog}: error: {target} refused {args.name}={args.value}: {reason}',
                      file=sys.stderr)
                return 1
            out.write(f'set {target} {args.name} = {value!r}\n')
            return 0
        except TimeoutError as exc:
            print(f'{prog}: error: {target}: {exc}', file=sys.stderr)
            return 1
