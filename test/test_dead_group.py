"""
In lockstep a group process that dies ends ``ceva-bench run`` at once, non-zero, naming it.

``ceva-bench run --groups bench --mode lockstep`` runs; its hardware group (plant emulator, open
and close detectors) is killed with SIGKILL. The run must end within :data:`END_S` of the kill
with a non-zero status, its first error line naming the group by its nodes and the status
``-9 (SIGKILL)``, no traceback, and the other group must be gone as well.
"""

import os
import signal
import subprocess
import sys
import threading
import time

from test_orphans import _children, _env, _poll, _running, START_S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
#: Seconds from the kill until ``ceva-bench run`` has exited: the run sees the death within
#: one look at its processes (50 ms), gives the other group 2 s to stop
#: (``DEAD_STOP_GRACE_S``) and tears down its own node (up to 1 s); the rest is margin.
END_S = 5.0
HARDWARE = 'plant_emulator,open_detector,close_detector'


def test_a_killed_group_ends_a_lockstep_run_at_once_naming_it(tmp_path):
    cmd = [os.path.join(BIN, 'ceva-bench'), 'run', '--groups', 'bench', '--mode', 'lockstep',
           '--cycles', '400']
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(tmp_path), stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    lines = []
    pump = threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True)
    pump.start()
    groups = []
    try:
        def running():  # both groups started and the run past its first progress line
            return p.poll() is not None or (
                len(_children(p.pid, 'ceva_ros.nodes.group')) == 2 and
                any(line.strip().endswith(' samples') for line in lines))
        assert _poll(running, START_S) and p.poll() is None, ''.join(lines)
        groups = _children(p.pid, 'ceva_ros.nodes.group')
        hardware = _children(p.pid, HARDWARE)
        assert len(hardware) == 1
        before = len(lines)
        t0 = time.monotonic()
        os.kill(hardware[0], signal.SIGKILL)
        try:
            rc = p.wait(timeout=60)
        finally:
            dt = time.monotonic() - t0
        pump.join(timeout=10)
        print(f'\nhardware group killed -> ceva-bench run exited {rc} in {dt:.3f} s')
        assert rc != 0
        assert dt < END_S, f'ceva-bench run took {dt:.1f} s to end after the kill'
        errors = [line.strip() for line in lines[before:] if line.startswith('ceva-bench run:')]
        assert errors, ''.join(lines[before:])
        first = errors[0]
        assert HARDWARE in first and 'exited with status -9 (SIGKILL)' in first, first
        assert 'Traceback' not in ''.join(lines)
        assert not any(_running(g) for g in groups)  # the other group was stopped too
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        for g in groups:
            if _running(g):
                os.kill(g, signal.SIGKILL)
