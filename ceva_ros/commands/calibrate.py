"""``ceva-bench calibrate``: the plant's open-loop calibration cases (placeholder)."""


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('calibrate', help='run the open-loop calibration cases')
    p.add_argument('--json', help='write the rows as JSON to this file')
    p.set_defaults(func=lambda args: 0)
