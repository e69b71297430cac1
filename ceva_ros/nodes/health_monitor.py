"""
Health monitor node: one aggregated health view of a running bench on ``/ceva/health``.

In the style of ``diagnostic_aggregator``: subscribes to ``/diagnostics``, keeps the latest
status of every node (name = node FQN, ``hardware_id`` = namespace), marks a node STALE when its
diagnostics stop arriving for ``stale_periods`` of its reporting period, and publishes every
``period_s`` (1 Hz) a ``diagnostic_msgs/DiagnosticArray`` on ``/ceva/health``: per bench
namespace one status named by the namespace (worst level of its nodes, ``nodes`` and the count
per level), followed by one status per node (its level, STALE included, its message and
values: ``achieved_rate_hz``, ``skipped_samples``, ``faults``, ..., plus ``age_s``,
``period_s``, ``reported_level``). ``/ceva/health`` is reliable and transient_local (depth 1):
a late subscriber gets the latest view at once. The aggregation is
:class:`ceva_ros.health.HealthAggregator` (no rclpy).

Parameters (read-only): ``period_s`` (1.0 s, [0.01, 60]), ``stale_periods`` (3.0, [1, 1000]),
``namespace`` ('' = every node, else only that bench namespace), ``forget_s`` (0 = never: a
node silent that long is dropped from the view).
``ros2 run ceva_ros health_monitor`` (``ceva-bench status --health`` prints its view).
"""

import sys
import time

from ceva_ros.health import (
    HealthAggregator, node_values, summary_values)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

HEALTH_TOPIC = '/ceva/health'
DIAGNOSTICS_TOPIC = '/diagnostics'
HEALTH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)

#: name -> (default, low, high, unit and description)
FLOAT_PARAMS = {
    'period_s': (1.0, 0.01, 60.0, 's: period of /ceva/health'),
    'stale_periods': (3.0, 1.0, 1000.0,
                      'reporting periods without diagnostics after which a node is STALE'),
    'forget_s': (0.0, 0.0, 1e6, 's: drop a node silent this long (0: never)'),
}


def _level_byte(level: int) -> bytes:
    return bytes([level])


class HealthMonitor(Node):
    """Aggregates ``/diagnostics`` into ``/ceva/health`` (see the module docstring)."""

    def __init__(self, context=None, parameter_overrides=None, node_name='health_monitor',
                 clock=None, **kwargs):
        """
        Declare the parameters, subscribe to /diagnostics, start the publishing timer.

        ``clock`` (seconds of a monotonic clock; default ``time.monotonic``) stamps each
        arrival and each view: the clock a node's staleness is judged on.
        """
        super().__init__(node_name, context=context,
                         parameter_overrides=list(parameter_overrides or []), **kwargs)
        self._now = clock or time.monotonic
        values = {}
        for name, (default, low, high, text) in FLOAT_PARAMS.items():
            # dynamic typing: an integer given for the float is accepted, the range is checked
            desc = ParameterDescriptor(dynamic_typing=True, read_only=True,
                                       description=f'{text}; range [{low:g}, {high:g}]')
            value = self.declare_parameter(name, float(default), desc).value
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not low <= value <= high):
                raise ValueError(f'parameter {name}={value!r} out of range: allowed '
                                 f'[{low:g}, {high:g}]')
            values[name] = float(value)
        ns = self.declare_parameter('namespace', '', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description="bench namespace to aggregate ('' = every node)")).value
        self.aggregator = HealthAggregator(stale_periods=values['stale_periods'],
                                           forget_s=values['forget_s'], namespace=ns or None)
        self.period_s = values['period_s']
        self.received = 0
        self.published = 0
        self._pub = self.create_publisher(DiagnosticArray, HEALTH_TOPIC, HEALTH_QOS)
        self._sub = self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                             self._on_diagnostics, DIAGNOSTICS_QOS)
        self._timer = self.create_timer(self.period_s, self.publish_health)

    def _on_diagnostics(self, msg) -> None:
        self.received += self.aggregator.update_array(msg.status, self._now())

    def health_array(self, now=None) -> DiagnosticArray:
        """Return the aggregated view at ``now`` (seconds of the node's clock; default: now)."""
        now = self._now() if now is None else now
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        for ns in self.aggregator.namespaces(now):
            summary = DiagnosticStatus(name=ns.namespace, hardware_id=ns.namespace,
                                       message=ns.message, level=_level_byte(ns.level))
            summary.values = [KeyValue(key=k, value=v) for k, v in summary_values(ns)]
            arr.status.append(summary)
            for node in ns.nodes:
                st = DiagnosticStatus(name=node.name, hardware_id=node.namespace,
                                      message=node.message, level=_level_byte(node.level))
                st.values = [KeyValue(key=k, value=v) for k, v in node_values(node)]
                arr.status.append(st)
        return arr

    def publish_health(self) -> None:
        """Publish the aggregated view on /ceva/health."""
        try:
            self._pub.publish(self.health_array())
            self.published += 1
        except Exception as exc:  # pragma: no cover - the monitor never dies of a bad status
            self.get_logger().error(f'health view failed: {exc}')


def main(args=None) -> int:
    """``ros2 run ceva_ros health_monitor [--ros-args -p period_s:=1.0]``."""
    from ceva_ros.ros.base_node import run_node
    return run_node(HealthMonitor, args)


if __name__ == '__main__':
    sys.exit(main())
