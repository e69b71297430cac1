"""
The harness's collector: every bench signal of one valve by sample index, and /diagnostics.

In the bench's own process (the ``one`` layout run in-process) it listens on the group's bus;
otherwise through DDS (raw CDR, transient_local in lockstep so that nothing is lost to
discovery). Decoding is left to :meth:`Collector.data` so that collecting costs the graph as
little as possible.
"""

import struct
import time
from typing import Any, Dict, List

from ceva_ros.ros import topics

#: The signals the collector records (topic-map keys): every 1 kHz signal of the graph.
WATCHED = ('servo_command', 'ecu_desired', 'valve_state', 'laser_lift', 'open_detector_state',
           'close_detector_state', 'b_hat', 'controller_status')

#: CDR little-endian encapsulation (4 bytes) then std_msgs/Header's stamp (int32 sec, uint32 nsec).
_CDR_STAMP = struct.Struct('<iI')


def make_collector(context, namespace: str, ts: float, lockstep: bool, bus=None,
                   latency: bool = False, watch=WATCHED, local=(), log_time=None):
    """
    Build the collector node (see the module docstring).

    ``bus``: the in-process group's bus; ``local``: the signals it produces (taken from the
    bus; every other signal through DDS). ``watch`` may be empty: the collector then takes
    only the low-rate topics (``/diagnostics``, ``faults/active``), whose messages it also
    keeps as CDR bytes with ``log_time()`` (ns) in :attr:`low_rate` for the run's bag.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    class Collector(Node):
        """Records the watched signals of one valve by sample index, and /diagnostics."""

        def __init__(self):
            super().__init__('ceva_collector', context=context, namespace=namespace)
            self.ts_ns = int(round(ts * 1e9))
            self.watch = tuple(watch)
            # raw samples by sample index: CDR bytes (DDS) or value tuples (bus)
            self.raw: Dict[str, Dict[int, Any]] = {key: {} for key in self.watch}
            self.diag: Dict[str, List[Dict[str, str]]] = {}
            self.levels: Dict[str, int] = {}
            self.arrivals: Dict[str, List[int]] = {}
            self.subs = []
            ts_ns = self.ts_ns
            for key in self.watch:
                t = topics.topic(key)
                store = self.raw[key]
                if bus is not None and key in local:
                    def on_bus(k, sample, value=None, store=store):  # (sec, nsec, p, v, e)
                        store[k] = sample[2:]
                    bus.subscribe(self.resolve_topic_name(t.name), on_bus)
                    continue
                arrivals = self.arrivals.setdefault(key, [])

                def on_raw(data, store=store, arrivals=arrivals):
                    sec, nsec = _CDR_STAMP.unpack_from(data, 4)
                    stamp = sec * 1_000_000_000 + nsec
                    store[(stamp + ts_ns // 2) // ts_ns] = data
                    if latency:  # one-hop latency: arrival (system clock) - stamp
                        arrivals.append(time.time_ns() - stamp)
                self.subs.append(self.create_subscription(
                    t.msg_type, t.name, on_raw, t.sub_qos(lockstep), raw=True))
            self._decoded: Dict[str, Dict[int, tuple]] = {}
            #: resolved topic -> [(log time ns, CDR bytes)] of the low-rate topics
            self.low_rate: Dict[str, list] = {'/diagnostics': []}
            self.diag_sub = self.create_subscription(
                DiagnosticArray, '/diagnostics', self._on_diag, topics.DIAGNOSTICS_QOS)
            t = topics.topic('faults_active')
            faults = self.low_rate[self.resolve_topic_name(t.name)] = []
            self.faults_sub = self.create_subscription(
                t.msg_type, t.name, lambda data: faults.append((self._log_time(), data)),
                t.sub_qos(lockstep), raw=True)

        def _log_time(self) -> int:
            return log_time() if log_time is not None else time.time_ns()

        def _on_diag(self, msg):
            from rclpy.serialization import serialize_message
            self.low_rate['/diagnostics'].append((self._log_time(), serialize_message(msg)))
            for st in msg.status:
                if st.hardware_id.rstrip('/') != namespace.rstrip('/'):
                    continue
                self.diag.setdefault(st.name, []).append(
                    {kv.key: kv.value for kv in st.values})
                self.levels[st.name] = st.level

        def count(self, key: str) -> int:
            return len(self.raw[key])

        @property
        def data(self) -> Dict[str, Dict[int, tuple]]:
            """Decode the samples: (position, velocity, effort) tuples by sample index."""
            from rclpy.serialization import deserialize_message
            for key in self.watch:
                dec = self._decoded.setdefault(key, {})
                cls = topics.topic(key).msg_type
                for k, m in self.raw[key].items():
                    if k in dec:
                        continue
                    if isinstance(m, tuple):
                        dec[k] = m
                        continue
                    m = deserialize_message(m, cls)
                    dec[k] = (tuple(m.position), tuple(m.velocity), tuple(m.effort))
            return self._decoded

        def matched(self) -> bool:
            return all(s.get_publisher_count() >= 1 for s in self.subs)

    return Collector()
