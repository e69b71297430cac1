"""``ceva-bench calibrate``: the plant's open-loop calibration cases against the paper."""

import json
import os
import sys

from ceva_ros.core.calibration import calibration_rows, check_targets
from ceva_ros.core.plant import PlantParams, PROFILES

COLUMNS = (
    ('oil_temp_c', 'T degC', '{:>7.1f}'),
    ('snubber', 'snub', '{!s:>5}'),
    ('peak_open_velocity_mps', 'v_open', '{:>7.3f}'),
    ('peak_close_velocity_mps', 'v_close', '{:>8.3f}'),
    ('opening_time_ms', 't_open ms', '{:>9.2f}'),
    ('closing_time_ms', 't_close ms', '{:>10.2f}'),
    ('landing_velocity_mps', 'v_land', '{:>7.3f}'),
    ('bounces', 'bounces', '{:>7d}'),
)


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('calibrate', help='run the open-loop calibration cases (section 2)',
                       description='Open-loop strokes of the nonlinear plant at several oil '
                                   'temperatures, checked against Figure 9 and Table 1.')
    p.add_argument('--json', metavar='FILE', help='write {"rows": [...], "checks": [...]}')
    p.add_argument('--profile', choices=PROFILES, default='effective',
                   help='parameter profile (default: effective; see docs/calibration.md)')
    p.set_defaults(func=run)


def format_table(rows) -> str:
    """Rows as a fixed-width table."""
    head = ' '.join(f'{h:>{len(fmt.format(rows[0][k]))}}' for k, h, fmt in COLUMNS)
    lines = [head]
    for r in rows:
        lines.append(' '.join(fmt.format(r[k]) for k, _, fmt in COLUMNS))
    return '\n'.join(lines)


def run(args) -> int:
    """Run the cases, print the table and the checks, write the JSON."""
    from ceva_ros import checks as argchecks
    if args.json:
        try:
            argchecks.output_file('--json', args.json)
        except argchecks.ArgumentRefused as exc:
            return argchecks.refuse('ceva-bench calibrate', exc)
    params = PlantParams.profile(args.profile)
    rows = calibration_rows(params)
    checks = check_targets(rows)
    print(f'plant profile: {args.profile}; velocities from the laser lift at Ts = 1 ms')
    print(format_table(rows))
    print()
    for c in checks:
        value = c['value']
        shown = f'{value:.3f}' if isinstance(value, float) else str(value)
        print(f'{"PASS" if c["ok"] else "FAIL"}  {c["check"]}: {shown} (target {c["target"]})')
    if args.json:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json, 'w') as f:
                json.dump({'profile': args.profile, 'rows': rows, 'checks': checks}, f,
                          indent=2)
        except OSError as exc:
            print(f'ceva-bench calibrate: error: --json {args.json}: cannot write: '
                  f'{exc.strerror or exc}', file=sys.stderr)
            return 1
        print(f'\nwrote {args.json}', file=sys.stderr)
    return 0 if all(c['ok'] for c in checks) else 1
