"""
No orphans: what the harness starts ends when the process that started it dies, SIGKILL too.

* The tie itself (:mod:`ceva_ros.ros.parentwatch`), with a plain Python child: started from
  the main thread it asks Linux for SIGTERM on its parent's death; started from a thread that
  ends first it survives that thread and watches its parent instead. Either way, its parent
  killed with SIGKILL, the child runs its SIGTERM handler and is gone within
  :data:`GONE_S`.
* ``ceva-bench run --groups bench --mode realtime`` killed with SIGKILL while its two group
  processes run their sample loops: both are gone within :data:`GONE_S`, and each took its
  normal way out (its sample log's last chunk, written on stop, is there).
* A harness holding a :class:`ceva_ros.recording.process.RecorderProcess` killed with
  SIGKILL: the recorder is gone within :data:`GONE_S` and closed its bag (metadata written).
"""

import glob
import os
import signal
import subprocess
import sys
import textwrap
import time

from ceva_ros.ros.samplelog import chunks
import pytest
from waiting import poll as _poll  # noqa: I100 (the tests' own helper)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
#: Seconds from the SIGKILL of the parent until every child is gone. The design's path: Linux
#: signals at once (or the watch sees it within 0.25 s), the child stops its loop (at most one
#: 50 ms executor turn), writes its last chunk and tears down (executor shutdown up to 1 s);
#: the rest is margin for a loaded machine.
GONE_S = 10.0
#: Seconds a process may take to come up on a loaded machine (interpreter, rclpy, discovery).
START_S = 120.0


def _env(tmp_path):
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['TMPDIR'] = str(tmp_path)  # the run's sample logs land here
    env['PYTHONPATH'] = os.pathsep.join(p for p in (ROOT, env.get('PYTHONPATH', '')) if p)
    env.pop('CEVA_PARENT_PID', None)
    return env


def _stat(pid):
    """Return (state, ppid) of a process, or None when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _running(pid):
    st = _stat(pid)
    return st is not None and st[0] not in ('Z', 'X')


def _children(pid, marker):
    """Return the pids of the children of ``pid`` whose command line holds ``marker``."""
    out = []
    for d in os.listdir('/proc'):
        if not d.isdigit():
            continue
        st = _stat(int(d))
        if st is None or st[1] != pid:
            continue
        try:
            with open(f'/proc/{d}/cmdline', 'rb') as f:
                cmd = f.read().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in cmd:
            out.append(int(d))
    return out


def _kill_and_time(parent, pids):
    """SIGKILL ``parent`` (and reap it); return the seconds until every pid of ``pids`` is gone."""
    t0 = time.monotonic()
    parent.kill()
    parent.wait(timeout=30)
    gone = _poll(lambda: not any(_running(p) for p in pids), GONE_S, 0.02)
    dt = time.monotonic() - t0
    left = [p for p in pids if _running(p)]
    assert gone, f'children {left} still run {dt:.1f} s after their parent was killed'
    return dt


def _end(pids):
    """Stop whatever the test started that still runs (by pid)."""
    for p in pids:
        if _running(p):
            os.kill(p, signal.SIGKILL)


CHILD = textwrap.dedent("""
    import os, signal, sys
    from ceva_ros.ros.parentwatch import tie_to_parent

    def bye(signum, frame):
        with open(sys.argv[1], 'w') as f:
            f.write(str(signum))
        sys.exit(0)

    signal.signal(signal.SIGTERM, bye)
    w = tie_to_parent()
    print(os.getpid(), 'signal' if w.signalled else '-', 'poll' if w.polling else '-',
          flush=True)
    print('echo', sys.stdin.readline().strip(), flush=True)
    while True:
        signal.pause()
""")

MIDDLE = textwrap.dedent("""
    import os, subprocess, sys, threading, time
    from ceva_ros.ros.parentwatch import child_env
    procs = []

    def start():  # the child, and its first line: it is tied
        procs.append(subprocess.Popen([sys.executable, '-c', sys.argv[1], sys.argv[2]],
                                      env=child_env(), stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True))
        procs.append(procs[0].stdout.readline().strip())
        procs.append(threading.get_native_id())
    if sys.argv[3] == 'thread':
        t = threading.Thread(target=start)
        t.start()
        t.join()  # the thread that started the child ends after the child tied itself
        end = time.monotonic() + 30.0
        while os.path.exists(f'/proc/self/task/{procs[2]}') and time.monotonic() < end:
            time.sleep(0.01)  # (join returns before the system thread is gone)
    else:
        start()
    child, info = procs[:2]
    child.stdin.write('ping\\n')
    child.stdin.flush()
    print(info, child.stdout.readline().strip(), flush=True)
    sys.stdin.read()
""")


@pytest.mark.parametrize('started_from', ['main', 'thread'])
def test_a_tied_child_outlives_its_starting_thread_and_ends_with_its_parent(
        tmp_path, started_from):
    marker = tmp_path / 'terminated'
    middle = subprocess.Popen(
        [sys.executable, '-c', MIDDLE, CHILD, str(marker), started_from], cwd=ROOT,
        env=_env(tmp_path), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    pid = None
    try:
        line = middle.stdout.readline().split()
        assert len(line) == 5, line
        pid, how, watch, echo = int(line[0]), line[1], line[2], ' '.join(line[3:])
        assert echo == 'echo ping'  # alive after its starting thread ended
        if started_from == 'main':
            assert (how, watch) == ('signal', '-')  # Linux signals the parent's death
        else:
            assert (how, watch) == ('-', 'poll')  # the thread's end must not end it: watched
        dt = _kill_and_time(middle, [pid])
        assert marker.read_text() == str(int(signal.SIGTERM))  # its SIGTERM handler ran
        print(f'\n{started_from}: parent killed -> child gone in {dt:.3f} s')
    finally:
        if middle.poll() is None:
            middle.kill()
            middle.wait()
        if pid is not None:
            _end([pid])


def test_a_killed_ceva_bench_run_leaves_no_group_process(tmp_path):
    cmd = [os.path.join(BIN, 'ceva-bench'), 'run', '--groups', 'bench', '--mode', 'realtime',
           '--cycles', '400']
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(tmp_path), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    groups = []
    try:
        assert _poll(lambda: len(_children(p.pid, 'ceva_ros.nodes.group')) == 2 or
                     p.poll() is not None, START_S)
        groups = _children(p.pid, 'ceva_ros.nodes.group')
        assert len(groups) == 2 and p.poll() is None

        def logs():
            return glob.glob(str(tmp_path / 'ceva-run-*' / '*.samples'))

        def running():  # both groups run their sample loops: a chunk each in their logs
            files = logs()
            return len(files) == 2 and all(os.path.getsize(f) > 0 for f in files) or \
                p.poll() is not None
        assert _poll(running, START_S) and p.poll() is None, 'the groups never ran'
        dt = _kill_and_time(p, groups)
        print(f'\nceva-bench run killed -> its {len(groups)} group processes gone in '
              f'{dt:.3f} s')
        for path in logs():  # the normal way out: the last chunk, written on stop
            last = list(chunks(path))[-1]
            assert last.get('meta', {}).get('done') is False, (path, last.get('meta'))
            assert last['meta']['k'] is not None
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        _end(groups)


HARNESS = textwrap.dedent("""
    import sys
    from ceva_ros.recording.process import RecorderProcess
    r = RecorderProcess(sys.argv[1], regex='^/orphans/').start(timeout=120.0)
    print(r.proc.pid, flush=True)
    sys.stdin.read()
""")


def test_a_killed_harness_leaves_no_recorder_and_its_bag_is_closed(tmp_path):
    bag = tmp_path / 'bag'
    h = subprocess.Popen([sys.executable, '-c', HARNESS, str(bag)], cwd=ROOT,
                         env=_env(tmp_path), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    pid = None
    try:
        line = h.stdout.readline().strip()
        assert line.isdigit(), f'the recorder did not start: {line!r}'
        pid = int(line)
        assert _running(pid) and (bag / 'metadata.yaml').exists() is False
        dt = _kill_and_time(h, [pid])
        print(f'\nharness killed -> its recorder gone in {dt:.3f} s')
        assert (bag / 'metadata.yaml').exists()  # closed on its normal way out
    finally:
        if h.poll() is None:
            h.kill()
            h.wait()
        if pid is not None:
            _end([pid])
