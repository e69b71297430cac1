"""
Lockstep clock node: drives every node of a lockstep graph one sample at a time.

See :mod:`ceva_ros.ros.lockstep` for the protocol. Parameters: ``Ts``, ``expected_nodes`` (how
many distinct nodes must acknowledge each step), ``start_sample``, ``samples`` (0 = forever),
``ack_timeout_s``, ``publish_clock``.
"""

import sys

from ceva_ros.ros.base_node import run_node
from ceva_ros.ros.lockstep import LockstepClock


def _make(**kwargs):
    clock = LockstepClock(**kwargs)
    clock.start()
    return clock


def main(args=None) -> int:
    """``ros2 run ceva_ros lockstep_clock --ros-args -p expected_nodes:=6``."""
    return run_node(_make, args)


if __name__ == '__main__':
    sys.exit(main())
