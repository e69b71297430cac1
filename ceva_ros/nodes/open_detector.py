"""``open_detector`` executable: the detector node with ``kind`` = open (Figure 11)."""

import sys

from ceva_ros.nodes.detector import DetectorNode
from ceva_ros.ros.base_node import run_node


def main(args=None) -> int:
    """``ros2 run ceva_ros open_detector``."""
    return run_node(lambda **kw: DetectorNode('open', **kw), args)


if __name__ == '__main__':
    sys.exit(main())
