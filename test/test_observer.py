"""
Watching a real-time run does not take the cores from its sample loops.

``ceva-bench run --mode realtime`` with its groups in other processes lowers its own watching
thread's priority (nice :data:`ceva_ros.harness.graph.OBSERVER_NICE`) for the run, so that
reading the groups' records never preempts a group's 1 kHz loop; a lockstep run, where the
observer is no competitor of a deadline, keeps its priority. Read from ``/proc`` while the
command runs: the main thread's nice value (field 19 of ``/proc/PID/task/PID/stat``).
"""

import os
import subprocess
import sys
import time

from ceva_ros.harness.graph import OBSERVER_NICE
import pytest

BIN = os.path.dirname(sys.executable)


def _nice(pid):
    try:
        with open(f'/proc/{pid}/task/{pid}/stat') as f:
            return int(f.read().rsplit(')', 1)[1].split()[16])
    except (OSError, IndexError, ValueError):
        return None


@pytest.mark.parametrize('mode, expected', [('realtime', OBSERVER_NICE), ('lockstep', 0)])
def test_the_observer_of_a_real_time_run_yields_to_its_groups(tmp_path, mode, expected):
    report = tmp_path / 'r.json'
    p = subprocess.Popen([os.path.join(BIN, 'ceva-bench'), 'run', '--groups', 'bench',
                          '--mode', mode, '--cycles', '4', '--namespace', f'/observer_{mode}',
                          '--report', str(report)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = set()
    deadline = time.monotonic() + 180.0  # (start-up and discovery on a loaded machine)
    try:
        while p.poll() is None and time.monotonic() < deadline:
            n = _nice(p.pid)
            if n is not None:
                seen.add(n)
            try:
                p.wait(0.02)
            except subprocess.TimeoutExpired:
                pass
        err = p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
        p.wait(30)
    assert p.returncode == 0, err[-500:]
    assert report.exists()
    assert max(seen) == expected, f'nice values seen: {sorted(seen)}'
