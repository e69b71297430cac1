"""
Launch-less harness: start the bench's process groups, run a scenario, collect, report, stop.

Tests and ``ceva-bench run`` use it, with the same runtime the executables use: the layout is a
partition of the six nodes into process groups (``groups=``: a preset of
:mod:`ceva_ros.nodes.registry`, ``one``, ``bench`` or ``each``, a ``:``/``,`` list, or a tuple
of tuples), and any node may be ``external``: left out and provided by another process (a
command the harness starts, or ``None`` for one the caller starts). A layout of one group runs
in this process (``replace`` may then swap a node for a user's class); every other group is its
own process, started as ``ros2 run`` would start it (:mod:`ceva_ros.harness.launch`). What a
run reports and records comes from the groups' own sample logs (:mod:`ceva_ros.ros.samplelog`):
the harness adds no 1 kHz DDS reader to the graph.

Every group starts held and is released on one sample once everything is matched (real time:
0.5 s ahead, on the wall clock's grid; lockstep: at once), so every process starts its cores
on the same sample and a real-time run with no late cross-process sample computes what a
lockstep run computes. Every wait is bounded; nothing sleeps to wait for behaviour. Tear-down
happens in :meth:`Graph.stop` / ``__exit__`` whatever happened before.

One job a module: :mod:`~ceva_ros.harness.graph` (the :class:`Graph`: start, run, stop, the
run's results), :mod:`~ceva_ros.harness.launch` (processes, parameters, release),
:mod:`~ceva_ros.harness.collect` (the harness's DDS reader: ``/diagnostics``, ``faults/active``
and what a test watches live), :mod:`~ceva_ros.harness.report` (the groups' records merged,
trace, cycles, the JSON report), :mod:`~ceva_ros.harness.live` (the Foxglove live view).
"""

from ceva_ros.harness.collect import WATCHED
from ceva_ros.harness.graph import CLASH_SETTLE_S, Graph, node_params, run_graph, START_DELAY_S
from ceva_ros.harness.launch import config_dir, ros_env

__all__ = ['CLASH_SETTLE_S', 'config_dir', 'Graph', 'node_params', 'ros_env', 'run_graph',
           'START_DELAY_S', 'WATCHED']
