"""
The whole valve in one process: the six bench nodes on the in-process bus, one sample clock.

``ros2 run ceva_ros valve`` builds the plant emulator, both detectors, the damping identifier,
the timing controller and the ECU timing generator in one process (node names as their own
executables use, so ``--params-file`` sections keyed ``/**`` or by node name and ``-r __ns:=``
work as usual), exchanging their signals on :class:`ceva_ros.ros.bus.LocalBus` and publishing
every topic to DDS for whoever subscribes (``ros2 topic echo``, a recorder, a user's node).

Real time (default): one :class:`ceva_ros.ros.scheduler.SampleScheduler` timer ticks every node
per sample, then delivers; this is the layout that holds 1 kHz on a 2-core machine
(docs/benchmarks.md). ``-p lockstep:=true``: an in-process :class:`ceva_ros.ros.lockstep.
LockstepClock` runs the steps as fast as the machine allows (``-p samples:=N`` to stop after
``N``; 0 runs until stopped), publishing ``/clock``. Parameters not declared by a node are
ignored by it, so ``-p oil_temp_c:=-3`` reaches the plant only.
"""

import sys

from ceva_ros.ros.base_node import run_node


def _make(context):
    from ceva_ros.ros.bus import LocalBus
    from ceva_ros.ros.graph import build_valve
    from ceva_ros.ros.lockstep import LockstepClock
    from ceva_ros.ros.scheduler import SampleScheduler
    bus = LocalBus(scheduled=True)
    nodes = build_valve(context, bus=bus)
    first = nodes[0]
    try:
        if first.lockstep:
            clock = LockstepClock(context=context, expected=[n.fqn for n in nodes], bus=bus,
                                  namespace=first.get_namespace())
            clock.start()
        else:
            clock = SampleScheduler(bus, first.Ts, context=context,
                                    namespace=first.get_namespace())
    except Exception:
        for n in nodes:
            n.destroy_node()
        raise
    return nodes + [clock]


def main(args=None) -> int:
    """``ros2 run ceva_ros valve --ros-args -r __ns:=/cyl1/intake -p oil_temp_c:=-3``."""
    return run_node(_make, args)


if __name__ == '__main__':
    sys.exit(main())
