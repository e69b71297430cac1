"""
Running the recorder as a program: shared options, the main loop, and a subprocess handle.

``bag_recorder`` (node executable) and ``ceva-bench record`` both call ``run_recorder``;
``RecorderProcess`` starts ``bag_recorder`` in its own process (what ``ceva-bench run --record``
uses, so that recording never competes with the graph for one interpreter's GIL). A recorder it
starts is tied to the process that started it (:mod:`ceva_ros.ros.parentwatch`): when that one
dies, however, the recorder closes its bag and exits.
"""

import argparse
import os
import signal
import subprocess
import sys
import threading
import time

READY_PREFIX = 'recording to '


def add_record_arguments(parser):
    """Add the recorder's options (as ``ros2 bag record`` names them) to ``parser``."""
    parser.add_argument('topics', nargs='*', help='topics to record (default: every topic)')
    parser.add_argument('-o', '--output', required=True, help='bag directory to create')
    parser.add_argument('-a', '--all', action='store_true',
                        help='record every topic (the default without topics or --regex)')
    parser.add_argument('-e', '--regex', help='record topics whose name matches this regex')
    parser.add_argument('-x', '--exclude-regex', dest='exclude',
                        help='never record topics whose name matches this regex')
    parser.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help='storage plugin (default mcap)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing bag at --output')
    parser.add_argument('--include-hidden-topics', dest='include_hidden', action='store_true',
                        help='also record hidden topics (a name part starting with _)')
    parser.add_argument('--duration', type=float, default=None,
                        help='stop after this many seconds (default: until SIGINT/SIGTERM)')
    parser.add_argument('--flush-period', type=float, default=1.0,
                        help='seconds between chunk flushes (bounds the loss of a SIGKILL)')
    parser.add_argument('--report-flush', action='store_true',
                        help='print "flushed N" on stdout after each flush (N: messages so far)')
    parser.add_argument('--progress', type=float, default=0.0,
                        help='print message counts to stderr every this many seconds')
    return parser


def check_record_arguments(args):
    """
    Check the recorder's options before the bag is created; return the topic list (or None).

    Raises ``ceva_ros.checks.UsageError`` (a bad topic name, regular expression or
    number) or ``BagError`` (the output exists or cannot be created), each naming the option.
    """
    from ceva_ros import checks
    from .bagio import prepare_output
    topics = ([checks.topic_name('TOPIC', t) for t in args.topics]
              if args.topics and not args.all else None)
    checks.regex('--regex', args.regex)
    checks.regex('--exclude-regex', args.exclude)
    checks.number('--duration', args.duration, low=0.0, low_open=True)
    checks.number('--flush-period', args.flush_period, low=0.0, low_open=True, high=3600.0)
    checks.number('--progress', args.progress, low=0.0, high=3600.0)
    if not args.overwrite:
        try:
            prepare_output(args.output)
        except Exception as exc:
            raise checks.PathError(f'-o {args.output}: {exc}') from None
    return topics


def run_recorder(args, prog='bag_recorder'):
    """
    Record until SIGINT/SIGTERM (or ``--duration``); return the process exit code.

    Started by a :class:`RecorderProcess`, SIGTERM also comes when the process that started it
    dies (:func:`ceva_ros.ros.parentwatch.tie_to_parent`): the bag is closed all the same.
    """
    from ceva_ros.ros.parentwatch import tie_to_parent
    tie_to_parent()
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()
    from .bagio import BagError
    from .recorder import Recorder

    stop = threading.Event()

    def _on_signal(signum, _frame):
        stop.set()

    try:
        topics = check_record_arguments(args)
    except ValueError as exc:
        print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr, flush=True)
        return getattr(exc, 'status', 2)
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def _subscribed(name, msgtype):
        print(f'subscribed {name} {msgtype}', flush=True)

    flushed = {'last': -1}

    def _flushed(total):
        if args.report_flush and total != flushed['last']:
            flushed['last'] = total
            print(f'flushed {total}', flush=True)

    recorder = Recorder(
        None, args.output, topics=topics, regex=None if args.all else args.regex,
        exclude=args.exclude, storage=args.storage, overwrite=args.overwrite,
        include_hidden=args.include_hidden, flush_period=args.flush_period,
        on_subscribe=_subscribed, on_flush=_flushed)
    try:
        try:
            recorder.start()
        except BagError as exc:
            print(f'{prog}: error: {exc}', file=sys.stderr, flush=True)
            return 1
        print(f'{READY_PREFIX}{args.output} ({args.storage})', flush=True)
        t0 = time.monotonic()
        last = t0
        while not stop.is_set() and not recorder.failed.is_set():
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if args.progress and now - last >= args.progress:
                last = now
                total = sum(recorder.counts.values())
                print(f'{prog}: {now - t0:.1f} s, {total} messages, '
                      f'{len(recorder.subscribed)} topics', file=sys.stderr, flush=True)
            stop.wait(0.2)
        try:
            counts = recorder.stop()
        except BagError as exc:
            print(f'{prog}: error: {exc}', file=sys.stderr, flush=True)
            return 1
        total = sum(counts.values())
        print(f'closed bag {args.output}: {total} messages on {len(counts)} topics', flush=True)
        for name in sorted(counts):
            print(f'  {name}: {counts[name]}', flush=True)
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class RecorderProcess:
    """
    The ``bag_recorder`` executable in a subprocess.

    ``start()`` returns once the bag is open (or raises ``RuntimeError`` with the recorder's
    message); ``stop()`` sends SIGINT and waits for the closed bag; ``kill()`` sends SIGKILL.
    ``lines`` holds what the recorder printed (``subscribed /topic type`` per topic).
    """

    def __init__(self, out_dir, topics=None, regex=None, exclude=None, storage='mcap',
                 overwrite=False, extra_args=(), env=None, python=None):
        """Configure the command line; nothing runs before ``start()``."""
        cmd = [python or sys.executable, '-m', 'ceva_ros.recording.process', '-o', str(out_dir),
               '-s', storage]
        if regex:
            cmd += ['-e', regex]
        if exclude:
            cmd += ['-x', exclude]
        if overwrite:
            cmd.append('--overwrite')
        cmd += list(extra_args)
        cmd += list(topics or ())
        self.cmd = cmd
        self.out_dir = str(out_dir)
        self.env = dict(os.environ if env is None else env)
        from ceva_ros.ros.environment import apply_defaults
        apply_defaults(self.env)
        self.proc = None
        self.lines = []
        self.errors = []
        self._ready = threading.Event()
        self._changed = threading.Condition()

    def _pump(self, stream, sink):
        for line in stream:
            with self._changed:
                sink.append(line.rstrip('\n'))
                if line.startswith(READY_PREFIX):
                    self._ready.set()
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def start(self, timeout=30.0):
        """Start the recorder and wait until its bag is open."""
        from ceva_ros.ros.parentwatch import child_env
        self.proc = subprocess.Popen(self.cmd, env=child_env(self.env), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        for stream, sink in ((self.proc.stdout, self.lines), (self.proc.stderr, self.errors)):
            threading.Thread(target=self._pump, args=(stream, sink), daemon=True).start()
        deadline = time.monotonic() + timeout
        with self._changed:
            while not self._ready.is_set():
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    break
                self._changed.wait(0.1)
        if not self._ready.is_set():
            self.proc.kill()
            self.proc.wait()
            raise RuntimeError('bag_recorder did not start: ' + ' | '.join(self.errors[-5:]))
        return self

    def wait_for_line(self, text, timeout=10.0):
        """Wait until the recorder printed a line containing ``text``; return True if so."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not any(text in line for line in self.lines):
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return any(text in line for line in self.lines)
                self._changed.wait(min(left, 0.1))
        return True

    def stop(self, timeout=20.0, sig=signal.SIGINT):
        """Ask the recorder to close the bag (SIGINT by default); return its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise

    def finish(self, timeout=20.0):
        """
        Stop the recorder at the end of a run; return None, or one line saying what went wrong.

        A recorder that exited by itself before it was asked to (killed, crashed, its disk
        full), that did not stop within ``timeout`` or that stopped with a non-zero status left
        an incomplete bag: the line names the bag, the recorder's status and its last error.
        """
        died = self.proc.poll() is not None
        try:
            rc = self.stop(timeout=timeout)
        except subprocess.TimeoutExpired:
            return (f'the recorder did not stop within {timeout:g} s and was killed; the bag '
                    f'{self.out_dir} is incomplete: `ceva-bench bag repair {self.out_dir}`')
        if not died and rc == 0:
            return None
        if rc < 0:
            try:
                status = f'killed by {signal.Signals(-rc).name}'
            except ValueError:
                status = f'killed by signal {-rc}'
        else:
            status = f'exit status {rc}'
        with self._changed:
            last = next((e for e in reversed(self.errors) if e.strip()), '')
        when = 'during the run' if died else 'when asked to close the bag'
        detail = f' ({" ".join(last.split())})' if last else ''
        return (f'the recorder died {when} ({status}){detail}; the bag {self.out_dir} is '
                f'incomplete: `ceva-bench bag info {self.out_dir}`, `ceva-bench bag repair '
                f'{self.out_dir}`')

    def kill(self):
        """SIGKILL the recorder (leaves the bag without metadata) and reap it."""
        self.proc.kill()
        return self.proc.wait()


def main(argv=None):
    """Entry point of the ``bag_recorder`` executable (``ros2 run ceva_ros bag_recorder``)."""
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()
    if argv is None:
        argv = sys.argv[1:]
    if '--ros-args' in argv:  # ros2 run passes ROS arguments after the program's own
        argv = argv[:argv.index('--ros-args')]
    parser = add_record_arguments(argparse.ArgumentParser(
        prog='bag_recorder', description='Record topics into a rosbag2 bag (MCAP or sqlite3).'))
    return run_recorder(parser.parse_args(argv), prog='bag_recorder')


if __name__ == '__main__':
    sys.exit(main())
