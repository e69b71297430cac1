"""``close_detector`` executable: the detector node with ``kind`` = close (Figure 11)."""

import sys

from ceva_ros.nodes.detector import DetectorNode
from ceva_ros.ros.base_node import run_node


def main(args=None) -> int:
    """``ros2 run ceva_ros close_detector``."""
    return run_node(lambda **kw: DetectorNode('close', **kw), args)


if __name__ == '__main__':
    sys.exit(main())
