"""
The process runner: the ``main()`` of every bench executable.

:func:`run_node` starts rclpy with the process's arguments (``--ros-args --params-file ...
-p ... -r __ns:=...``), builds the process group's nodes, runs its sample clock until SIGINT or
SIGTERM and tears everything down; a process started by the harness also stops so when the
process that started it dies (:mod:`ceva_ros.ros.parentwatch`). LOCALHOST discovery unless the
user set otherwise. A user's mistake (a bad parameter value, a missing or malformed params
file, an invalid namespace or node name) ends the process with status 2 and one line naming it,
never a traceback. A node of the process's name and namespace that runs already in another
process ends it with status 3 before it builds its nodes (:mod:`ceva_ros.ros.duplicates`).
"""

import gc
import os
import signal
import sys
from typing import Any, Callable, List, Optional

from ceva_ros.ros import duplicates
from ceva_ros.ros.environment import apply_defaults
from ceva_ros.ros.group import ProcessGroup
from ceva_ros.ros.parentwatch import tie_to_parent

import rclpy
from rclpy.signals import SignalHandlerOptions


DUPLICATE_EXIT = 3  # a node of this process's name and namespace runs already


def tune_gc() -> None:
    """
    Keep Python's garbage collector out of the 1 kHz loop (a full collection stalls it).

    Everything allocated during start-up is frozen (never scanned again) and the thresholds of
    the older generations are raised, so a collection only scans the few young objects. The
    oldest generation is never collected automatically (a full collection of a large heap is a
    pause of many milliseconds); the hot paths allocate no reference cycles, so nothing
    accumulates there.
    """
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 50, 1_000_000_000)


def _one_line(exc: BaseException) -> str:
    """Return a user-facing line for an exception of rclpy's start-up (no traceback)."""
    text = str(exc).strip().splitlines()
    first = text[0] if text else type(exc).__name__
    return first[:300]


def check_ros_args(argv: List[str]) -> Optional[str]:
    """
    Return what is wrong with the ROS arguments of a command line (None when nothing is).

    Checked before rcl sees them, so that the user gets one line naming the argument: a
    ``--params-file`` that is missing, unreadable, not YAML or not a mapping of node names to
    ``ros__parameters``; a ``-r __ns:=`` / ``-r __node:=`` that is not a valid ROS name.
    """
    import yaml
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    if '--ros-args' not in argv:
        return None
    args = argv[argv.index('--ros-args') + 1:]
    for i, a in enumerate(args):
        nxt = args[i + 1] if i + 1 < len(args) else None
        if a == '--params-file':
            if nxt is None:
                return '--params-file: a file name is missing'
            try:
                with open(nxt) as f:
                    doc = yaml.safe_load(f)
            except OSError as exc:
                return f'--params-file {nxt}: {exc.strerror or exc}'
            except yaml.YAMLError as exc:
                return f'--params-file {nxt}: not YAML ({str(exc).splitlines()[0]})'
            if not isinstance(doc, dict) or not all(
                    isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
                return (f'--params-file {nxt}: not a ROS params file (a mapping of node names '
                        'to ros__parameters)')
        elif a in ('-r', '--remap') and nxt is not None and ':=' in nxt:
            name, _, value = nxt.partition(':=')
            try:
                if name == '__ns':
                    validate_namespace(value)
                elif name == '__node':
                    validate_node_name(value)
            except Exception as exc:
                return f'{a} {nxt}: {_one_line(exc)}'
    return None


def unknown_parameters(nodes) -> List[str]:
    """Return the parameter overrides of the process that no node of it declares."""
    declared, given = set(), set()
    for n in nodes:
        declared.update(n._parameters)
        declared.add(f'{n.get_name()}.block_class')  # (``-p NODE.block_class:=``, one node's)
        given.update(getattr(n, '_parameter_overrides', {}) or {})
    return sorted(given - declared)


def unknown_parameters_text(nodes, unknown: List[str]) -> str:
    """
    Say which parameter overrides no node of the process declares, and which nodes got them.

    ``no node of this process declares nope (given to /ceva/plant_emulator)``: an override of
    ``-p NAME:=`` or in a ``/**`` section reaches every node of the process, one in a section
    keyed by a node only that node.
    """
    parts = []
    for name in unknown:
        to = [n.get_fully_qualified_name() for n in nodes
              if name in (getattr(n, '_parameter_overrides', {}) or {})]
        parts.append(f'{name} (given to {", ".join(to)})' if to else name)
    return f'no node of this process declares {"; ".join(parts)}'


def _groups_of(made) -> list:
    """Return the process groups behind what a node factory returned (group, node or list)."""
    items = list(made) if isinstance(made, (list, tuple)) else [made]
    groups, nodes = [], []
    for item in items:
        if isinstance(item, ProcessGroup):
            groups.append(item)
            nodes.extend(item.nodes)
        else:
            nodes.append(item)
            group = getattr(item, 'group', None)
            if group is not None and group not in groups:
                groups.append(group)
    return groups, nodes


def run_node(node_factory: Callable[..., Any], args: Optional[List[str]] = None,
             prog: Optional[str] = None) -> int:
    """
    Run a process group until SIGINT/SIGTERM.

    ``node_factory(context=)`` returns a :class:`ceva_ros.ros.group.ProcessGroup`, a node, or a
    list of them (all in one executor). The group's sample clock drives the process; a lockstep
    group runs as its inputs arrive.
    """
    tie_to_parent()  # SIGTERM (the way out below) when the process that started this one dies
    apply_defaults()  # LOCALHOST discovery, the Fast DDS profile (docs/networking.md)
    import faulthandler
    faulthandler.enable()  # a crash in C (the DDS library, say) leaves its traceback on stderr
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    prog = prog or os.path.basename(sys.argv[0] or 'ceva_ros')
    argv = args if args is not None else sys.argv
    wrong = check_ros_args(list(argv))
    if wrong is not None:
        print(f'{prog}: error: {wrong}', file=sys.stderr)
        return 2
    context = rclpy.Context()
    try:
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # a malformed --ros-args / params file
        print(f'{prog}: error: ROS arguments refused: {_one_line(exc)}', file=sys.stderr)
        return 2
    running = {}
    budget = duplicates.check_budget_s()
    if budget > 0:  # before any node of this process exists (nothing for the others to see)
        names = getattr(node_factory, 'node_names', None)
        expected = duplicates.expected_names(names, argv) if names else None
        running = duplicates.find_running(context, expected, budget)
        if running and expected is not None:  # (else: checked against the nodes once built)
            print(duplicates.refusal(prog, running), file=sys.stderr)
            rclpy.try_shutdown(context=context)
            return DUPLICATE_EXIT
    stop = []
    stopped = Future()

    def on_signal(signum, frame):
        # Runs in the main thread at the next Python callback (or spin return); completing the
        # future ends spin_until_future_complete at once.
        stop.append(signum)
        if not stopped.done():
            stopped.set_result(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    nodes = []
    groups = []
    executor = None
    try:
        try:
            made = node_factory(context=context)
            groups, nodes = _groups_of(made)
            mine = {n.get_fully_qualified_name(): running.get(n.get_fully_qualified_name())
                    for n in nodes}  # (a factory that does not say its names in advance)
            mine = {q: who for q, who in mine.items() if who}
            if mine:
                print(duplicates.refusal(prog, mine), file=sys.stderr)
                return DUPLICATE_EXIT
            for g in groups:
                g.start()
                if g.sample_log is not None and g.nodes:  # the host's chunk interval
                    g.sample_log.flush_samples = g.host.params['sample_log_flush_samples']
            unknown = unknown_parameters(nodes)
            if unknown:  # reported, not fatal: a shared params file may hold more
                text = unknown_parameters_text(nodes, unknown)
                for n in nodes:
                    if hasattr(n, 'warnings'):
                        n.warnings['unknown_parameters'] = text
                print(f'{prog}: warning: {text}', file=sys.stderr)
        except ValueError as exc:
            print(f'{prog}: error: {exc}', file=sys.stderr)
            return 2
        except Exception as exc:  # rclpy refusing a name, a namespace, an override
            print(f'{prog}: error: {_one_line(exc)}', file=sys.stderr)
            return 2
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        for g in groups:  # (the first log call of a process also sets up its logging: now)
            g.host.get_logger().info(
                f'process group {",".join(g.member_names())}: '
                f'{"lockstep" if g.lockstep else "real time"}, Ts {g.host.timebase.Ts:g} s')
        tune_gc()
        driver = next((g.clock for g in groups if g.clock is not None and
                       g.clock.drives_executor), None)
        while not stop and context.ok():
            if driver is not None:
                driver.spin(executor, lambda: bool(stop) or not context.ok())
            else:
                # one long spin rather than a spin_once per event (about 20 % less CPU at
                # 1 kHz), whose finite timeout keeps the EventsExecutor firing timers
                executor.spin_until_future_complete(stopped, timeout_sec=0.25)
        return 0
    finally:
        # (the stop handler stays until the end: a second SIGTERM or SIGINT during the way out,
        # the parent's death after a stop, say, must not kill the process before its sample
        # log's last chunk is written)
        for g in groups:  # what the sample logs hold, before anything is torn down
            try:
                g.close_log()
            except OSError as exc:
                print(f'{prog}: error: sample log: {exc}', file=sys.stderr)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            try:
                node.destroy_node()
            except Exception:  # pragma: no cover - tear-down never raises
                pass
        rclpy.try_shutdown(context=context)
        for s, h in old.items():
            signal.signal(s, h)
