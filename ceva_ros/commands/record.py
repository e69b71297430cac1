"""``ceva-bench record``: record the bench's topics into a rosbag2 bag (``ros2 bag record``)."""


def _run(args):
    from ceva_ros.recording.process import run_recorder
    return run_recorder(args, prog='ceva-bench record')


def add_parser(sub):
    """Register the subcommand."""
    from ceva_ros.recording.process import add_record_arguments
    p = sub.add_parser('record', help='record topics into a rosbag2 bag (MCAP or sqlite3)')
    add_record_arguments(p)
    p.set_defaults(func=_run)
