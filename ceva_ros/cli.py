"""
``ceva-bench``: the bench's one command-line tool, with subcommands.

Each subcommand lives in its own module under ``ceva_ros.commands`` and provides
``add_parser(subparsers)`` which registers itself and sets ``func`` on its parser.

A user's mistake never shows a traceback: a usage error (an option the command line itself
gets wrong) is one line on stderr and exit status 2; a failure (a path, a bag, the graph) is
one line naming the culprit and exit status 1. Anything else that escapes a subcommand is
turned into one line plus a hint by :func:`main`; ``--debug`` (anywhere on the command line)
or ``CEVA_DEBUG=1`` shows the traceback instead.
"""

import argparse
import importlib
import os
import sys
import traceback

from ceva_ros.checks import one_line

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
    'ceva_ros.commands.status',
    'ceva_ros.commands.param',
)

#: Exit status of a usage error (argparse's), of a failure, and of an interrupted command.
EXIT_USAGE, EXIT_FAILURE, EXIT_INTERRUPTED = 2, 1, 130

DEBUG_FLAG = '--debug'


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block) and exit status 2."""

    def error(self, message):
        """Print ``PROG: error: MESSAGE (see PROG -h)`` on stderr and exit with status 2."""
        self.exit(EXIT_USAGE, f'{self.prog}: error: {one_line(message)} '
                              f'(see {self.prog} -h)\n')


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every available subcommand."""
    parser = OneLineParser(
        prog='ceva-bench', description='Emulated CEVA test bench (camless engine valve actuator).',
        epilog=f'{DEBUG_FLAG} (anywhere) or CEVA_DEBUG=1 shows the traceback of an unexpected '
               'error.')
    parser.add_argument(DEBUG_FLAG, action='store_true', help=argparse.SUPPRESS)
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=OneLineParser)
    sub.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:  # pragma: no cover - shows up in the CLI help
            print(f'ceva-bench: subcommand module {name} unavailable: {one_line(exc)}',
                  file=sys.stderr)
            continue
        module.add_parser(sub)
    return parser


def _debug_requested(argv) -> bool:
    return DEBUG_FLAG in argv or os.environ.get('CEVA_DEBUG', '') not in ('', '0')


def main(argv=None) -> int:
    """Entry point of ``ceva-bench``: parse, run the subcommand, never show a raw traceback."""
    # Networking rule: DDS traffic stays on loopback unless the user opts out explicitly.
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()  # (and the Fast DDS profile: docs/networking.md)
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _debug_requested(argv)
    if DEBUG_FLAG in argv:
        argv = [a for a in argv if a != DEBUG_FLAG]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: -h (0) or a usage error (2, message printed)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    prog = f'ceva-bench {args.command}'
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print(f'{prog}: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `ceva-bench echo ... | head`: the reader left
        try:
            sys.stdout = open(os.devnull, 'w')
        except OSError:  # pragma: no cover
            pass
        return 0
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_FAILURE
    except Exception as exc:  # the last resort: one line, the traceback on request
        if debug:
            traceback.print_exc()
        else:
            print(f'{prog}: unexpected error: {type(exc).__name__}: {one_line(exc)} '
                  f'(run with {DEBUG_FLAG} or CEVA_DEBUG=1 for the traceback)', file=sys.stderr)
        return EXIT_FAILURE
    return int(rc or 0)


if __name__ == '__main__':
    sys.exit(main())
