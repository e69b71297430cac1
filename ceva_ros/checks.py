"""
Up-front checks of ``ceva-bench`` arguments: output paths, ROS names, numbers.

Every subcommand checks its output paths before any work starts, so that a run's results are
never lost to a path that cannot be written after the run. A refused argument raises
:class:`UsageError` (the command line itself is wrong: exit status 2) or :class:`PathError`
(the file system refuses: exit status 1), each with a one-line message naming the option, the
path and what is wrong. No rclpy import at module level.
"""

import math
import os
from pathlib import Path
import re
import tempfile


def one_line(text) -> str:
    """Return ``text`` on one line (whitespace runs, newlines included, become one space)."""
    return ' '.join(str(text).split())


class ArgumentRefused(ValueError):
    """An argument refused before any work starts; ``status`` is the exit status."""

    status = 1


class UsageError(ArgumentRefused):
    """The command line itself is wrong (a name, a number, a combination): exit status 2."""

    status = 2


class PathError(ArgumentRefused):
    """A path the command must read or write cannot be used: exit status 1."""

    status = 1


#: ROS 2 namespace token rule (rcl): alphanumerics and ``_``, not starting with a digit.
_TOKEN = r'[A-Za-z_][A-Za-z0-9_]*'
_NAMESPACE = re.compile(rf'/|(/{_TOKEN})+')
_TOPIC = re.compile(rf'(/{_TOKEN})+')
#: rcl's length limits: a namespace (RMW_NAMESPACE_MAX_NAME_LENGTH less the node name room),
#: a fully qualified topic name (255 less the 8 bytes of the DDS prefix).
MAX_NAMESPACE_LENGTH = 245
MAX_TOPIC_LENGTH = 247
#: Highest ROS_DOMAIN_ID that Fast DDS's default port mapping allows.
MAX_DOMAIN_ID = 232


def _first_existing(path: Path) -> Path:
    probe = path
    while not probe.exists() and not probe.is_symlink():
        if probe.parent == probe:
            break
        probe = probe.parent
    return probe


def _check_parent(option: str, path: Path) -> None:
    """Raise PathError unless the nearest existing ancestor of ``path`` is a writable dir."""
    parent = path.parent if str(path.parent) else Path('.')
    probe = _first_existing(parent)
    if not probe.is_dir():
        raise PathError(f'{option} {path}: {probe} is a file, not a directory')
    _writable(option, path, probe)


def _writable(option: str, path: Path, directory: Path) -> None:
    """Raise PathError unless a file can be created in ``directory`` (tried, then removed)."""
    if not os.access(directory, os.W_OK | os.X_OK):
        raise PathError(f'{option} {path}: directory {directory} is not writable')
    try:  # root passes os.access everywhere: a read-only or special file system does not
        fd, name = tempfile.mkstemp(prefix='.ceva-bench-probe-', dir=directory)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise PathError(f'{option} {path}: cannot write in directory {directory}: '
                        f'{exc.strerror or exc}') from None


def _given_path(option: str, path) -> Path:
    """Refuse a path that no file system takes (empty, or with a NUL character)."""
    if path is None or str(path) == '':
        raise UsageError(f'{option}: an empty path')
    if '\x00' in str(path):
        raise UsageError(f'{option} {str(path)!r}: a path cannot contain a NUL character')
    return Path(path)


def output_file(option: str, path) -> Path:
    """
    Check that a file can be written at ``path`` (created, or replaced if a file is there).

    Raises :class:`PathError` when ``path`` is a directory, an existing file is not writable,
    or its parent cannot be created or written (a file in the way, no write permission).
    """
    path = _given_path(option, path)
    if path.is_dir():
        raise PathError(f'{option} {path}: is a directory, not a file')
    if path.exists() and not os.access(path, os.W_OK):
        raise PathError(f'{option} {path}: the file exists and is not writable')
    _check_parent(option, path)
    return path


def output_dir(option: str, path, must_not_exist: bool = False) -> Path:
    """
    Check that a directory can be created (or, unless ``must_not_exist``, used) at ``path``.

    Raises :class:`PathError` when ``path`` is a file, exists when it must not, is not
    writable, or its parent cannot be created or written.
    """
    path = _given_path(option, path)
    if path.exists() or path.is_symlink():
        if must_not_exist:
            raise PathError(f'{option} {path}: exists already; not overwriting it')
        if not path.is_dir():
            raise PathError(f'{option} {path}: is a file, not a directory')
        _writable(option, path, path)
        return path
    _check_parent(option, path)
    return path


def make_parent(path) -> None:
    """Create the parent directories of ``path`` (after :func:`output_file` accepted it)."""
    parent = Path(path).absolute().parent
    parent.mkdir(parents=True, exist_ok=True)


def not_inside(option: str, path, other_option: str, other) -> None:
    """Refuse ``path`` inside (or equal to) the directory ``other`` (e.g. a report in a bag)."""
    if path is None or other is None:
        return
    a, b = Path(path).absolute(), Path(other).absolute()
    if a == b or b in a.parents:
        raise UsageError(f'{option} {path}: inside {other_option} {other}; '
                         f'give a path outside it')


def namespace(option: str, value: str) -> str:
    """
    Return ``value`` as an absolute ROS namespace; a leading ``/`` is added if missing.

    Raises :class:`UsageError` for spaces, other characters than alphanumerics, ``_`` and
    ``/``, a token starting with a digit, a repeated or trailing ``/``, an empty value.
    """
    ns = value if value.startswith('/') else '/' + value
    if not value or len(ns) > MAX_NAMESPACE_LENGTH or not _NAMESPACE.fullmatch(ns):
        raise UsageError(f'{option} {value!r}: not a valid ROS namespace (tokens of letters, '
                         'digits and _ not starting with a digit, separated by single /)')
    return ns


def topic_name(option: str, value: str) -> str:
    """Return ``value`` as an absolute topic name, or raise :class:`UsageError`."""
    name = value if value.startswith('/') else '/' + value
    if len(name) > MAX_TOPIC_LENGTH or not _TOPIC.fullmatch(name):
        raise UsageError(f'{option} {value!r}: not a valid ROS topic name (tokens of letters, '
                         'digits and _ not starting with a digit, separated by single /)')
    return name


def number(option: str, value, low: float = -math.inf, high: float = math.inf,
           low_open: bool = False, none_ok: bool = True):
    """Return ``value`` if finite (or None) and inside the range, else raise UsageError."""
    if value is None:
        if none_ok:
            return value
        raise UsageError(f'{option}: a value is required')
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        lo = '(' if low_open else '['
        hi = 'inf)' if high == math.inf else f'{high:g}]'
        raise UsageError(f'{option} {value!r}: out of range, allowed {lo}{low:g}, {hi}')
    return value


def domain_id(option: str, value, environ=None):
    """
    Return the ROS domain id of a run: ``value``, else ``$ROS_DOMAIN_ID``, else None.

    Raises :class:`UsageError` when either is not an integer in ``[0, MAX_DOMAIN_ID]``.
    """
    environ = os.environ if environ is None else environ
    source = option
    if value is None:
        text = environ.get('ROS_DOMAIN_ID', '').strip()
        if not text:
            return None
        source = 'ROS_DOMAIN_ID'
        try:
            value = int(text)
        except ValueError:
            raise UsageError(f'ROS_DOMAIN_ID={text!r} (environment): not an integer in '
                             f'[0, {MAX_DOMAIN_ID}]') from None
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise UsageError(f'{source} {value}: out of range, allowed [0, {MAX_DOMAIN_ID}]')
    return value


def regex(option: str, value):
    """Return ``value`` compiled, or raise :class:`UsageError` naming the option."""
    if value is None:
        return None
    try:
        return re.compile(value)
    except re.error as exc:
        raise UsageError(f'{option} {value!r}: not a valid regular expression ({exc})') from None


def refuse(prog: str, exc: ArgumentRefused, stream=None) -> int:
    """Print the one-line message of ``exc`` for ``prog``; return its exit status."""
    import sys
    print(f'{prog}: error: {one_line(exc)}', file=stream if stream is not None else sys.stderr)
    return exc.status


def run_arguments(args):
    """
    Check ``ceva-bench run``'s names, numbers and output paths before the graph starts.

    Normalises ``args.namespace`` (absolute) and returns the ROS domain id of the run
    (``--domain-id``, else ``$ROS_DOMAIN_ID``, else None). ``--record`` must not exist (a bag
    is never overwritten), ``--report`` must be writable and outside the bag.
    """
    args.namespace = namespace('--namespace', args.namespace)
    domain = domain_id('--domain-id', args.domain_id)
    if args.settle is not None and not 0 <= args.settle < max(args.cycles, 1):
        raise UsageError(f'--settle {args.settle}: out of range, allowed [0, --cycles '
                         f'{args.cycles})')
    if args.record is not None:
        output_dir('--record', args.record, must_not_exist=True)
    if args.report is not None:
        output_file('--report', args.report)
        not_inside('--report', args.report, '--record', args.record)
    return domain
