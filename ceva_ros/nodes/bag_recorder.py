"""
``bag_recorder``: record the bench's topics into a rosbag2 bag (as ``ros2 bag record``).

Same options as ``ceva-bench record`` (see ``ceva_ros.recording.process``).
"""

import argparse
import os
import sys


def main(argv=None):
    """Entry point of the ``bag_recorder`` executable."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from ceva_ros.recording.process import add_record_arguments, run_recorder
    if argv is None:
        argv = sys.argv[1:]
    if '--ros-args' in argv:  # ros2 run passes ROS arguments after the program's own
        argv = argv[:argv.index('--ros-args')]
    parser = add_record_arguments(argparse.ArgumentParser(
        prog='bag_recorder', description='Record topics into a rosbag2 bag (MCAP or sqlite3).'))
    return run_recorder(parser.parse_args(argv), prog='bag_recorder')


if __name__ == '__main__':
    sys.exit(main())
