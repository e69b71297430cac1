"""
``ros2 run ceva_ros valve`` as a user starts it: per-node rate and period p99 from /diagnostics.

Starts the valve executable (``python -m ceva_ros.nodes.valve``, what the console script runs)
with ``-r __ns:=/valve_bench`` and any extra ``--ros-args`` given after ``--``, listens only to
``/diagnostics`` for ``--duration`` seconds (a light observer: nothing else subscribes, so no
topic goes to DDS), stops it with SIGINT and prints per node the median and lowest achieved rate
and the median and worst period deviation p99 of its 1 s windows (the first two windows, start-up,
left out), and the process's CPU.

    .venv/bin/python benchmarks/valve.py --duration 30
    .venv/bin/python benchmarks/valve.py --duration 30 -- -p spin_margin_s:=0.0
"""

import argparse
import os
import signal
import statistics
import subprocess
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(151 + os.getpid() % 80))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=30.0)
    p.add_argument('ros_args', nargs='*', help='extra --ros-args for the valve (after --)')
    args = p.parse_args(argv)
    import rclpy
    from ceva_ros.ros import topics
    from ceva_ros.ros.lockstep import spin_until
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    ns = '/valve_bench'
    cmd = [sys.executable, '-m', 'ceva_ros.nodes.valve', '--ros-args', '-r', f'__ns:={ns}',
           *args.ros_args]
    print(f'settings: {" ".join(cmd[1:])}, {args.duration:g} s, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, '
          f'discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, {os.cpu_count()} cores')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        x for x in (ROOT, os.environ.get('PYTHONPATH', '')) if x))
    proc = subprocess.Popen(cmd, env=env)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = EventsExecutor(context=context)
    node = Node('valve_bench_listener', context=context)
    diag = {}

    def on_diag(msg):
        for st in msg.status:
            if st.hardware_id == ns:
                diag.setdefault(st.name, []).append({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, topics.DIAGNOSTICS_QOS)
    executor.add_node(node)
    try:
        spin_until(executor, lambda: len(diag) >= 6 or proc.poll() is not None, 30.0)
        cpu0 = cpu_seconds(proc.pid)
        spin_until(executor, lambda: proc.poll() is not None, args.duration)
        cpu1 = cpu_seconds(proc.pid)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=10)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    print(f'\n{"node":34s} {"windows":>7} {"rate median":>11} {"rate min":>8} '
          f'{"p99 median":>10} {"p99 worst":>9}')
    for name, windows in sorted(diag.items()):
        w = windows[2:] or windows
        rates = [float(x['achieved_rate_hz']) for x in w]
        p99 = [float(x['period_dev_p99_ms']) for x in w]
        print(f'{name:34s} {len(w):7d} {statistics.median(rates):11.1f} {min(rates):8.1f} '
              f'{statistics.median(p99):10.3f} {max(p99):9.3f}')
    print(f'process CPU: {100.0 * (cpu1 - cpu0) / args.duration:.0f} % of one core '
          f'(goals of issue 4: >= 995 Hz, p99 <= 0.5 ms)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
