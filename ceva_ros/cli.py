"""
``ceva-bench``: the bench's one command-line tool, with subcommands.

Each subcommand lives in its own module under ``ceva_ros.commands`` and provides
``add_parser(subparsers)`` which registers itself and sets ``func`` on its parser.
"""

import argparse
import importlib
import os
import sys

# Modules providing subcommands; a module that fails to import is reported, not fatal.
SUBCOMMAND_MODULES = (
    'ceva_ros.commands.calibrate',
    'ceva_ros.commands.run',
    'ceva_ros.commands.record',
    'ceva_ros.commands.bag',
    'ceva_ros.commands.topics',
    'ceva_ros.commands.plot',
    'ceva_ros.commands.export',
    'ceva_ros.commands.experiment',
)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog='ceva-bench', description='Emulated CEVA test bench (camless engine valve actuator).')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:  # pragma: no cover - shows up in the CLI help
            print(f'ceva-bench: subcommand module {name} unavailable: {exc}', file=sys.stderr)
            continue
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of ``ceva-bench``."""
    # Networking rule: DDS traffic stays on loopback unless the user opts out explicitly.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    parser = build_parser()
    args = parser.parse_args(argv)
    rc = args.func(args)
    return int(rc or 0)


if __name__ == '__main__':
    sys.exit(main())
