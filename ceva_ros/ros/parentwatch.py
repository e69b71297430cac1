"""
A bench process ends with the process that started it, however that one dies (SIGKILL too).

The harness (:mod:`ceva_ros.harness.launch`) and the recorder's handle
(:mod:`ceva_ros.recording.process`) start every process with :func:`child_env`: its own pid in
``CEVA_PARENT_PID``. The started process calls :func:`tie_to_parent` first thing (the process
runner :func:`ceva_ros.ros.runner.run_node` and the recorder do), which asks Linux to send it
SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGTERM)``) and then checks that the
parent is still there (it may have died before the call). SIGTERM takes the process's normal
way out: the sample loop stops, the sample log writes its last chunk, the recorder closes its
bag, the nodes are destroyed, exit status 0.

Linux sends that signal when the *thread* that started the process ends, not only the process.
A process started from a thread other than the main thread (which may end long before the
process that started it) is told so (``CEVA_PARENT_POLL_ONLY``): it does not ask for the signal
and watches its parent instead, every :data:`POLL_S`, from a daemon thread: once ``os.getppid()``
is no longer the pid it started with, or the pid of ``CEVA_PARENT_PID`` is gone, it sends itself
SIGTERM. The same watch runs where ``prctl`` is not available. A process without
``CEVA_PARENT_PID`` (started by hand, by ``ros2 run``, by a launch file) is left alone.
"""

import os
import signal
import sys
import threading
import time
from typing import Dict, Mapping, Optional

#: The environment variable that holds the pid of the process that started this one.
PARENT_PID_ENV = 'CEVA_PARENT_PID'
#: Set to ``1`` when the starting thread is not the main thread: watch the parent, no prctl.
POLL_ONLY_ENV = 'CEVA_PARENT_POLL_ONLY'
#: Seconds between two looks at the parent of the watching thread.
POLL_S = 0.25
#: ``prctl`` option of the parent-death signal (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def child_env(env: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """
    Return the environment of a process started now from this thread: ``env`` plus the tie.

    ``env`` defaults to this process's environment. ``CEVA_PARENT_PID`` is this process's pid;
    ``CEVA_PARENT_POLL_ONLY`` is ``1`` when this is not the main thread (see the module).
    """
    out = dict(os.environ if env is None else env)
    out[PARENT_PID_ENV] = str(os.getpid())
    if threading.current_thread() is threading.main_thread():
        out.pop(POLL_ONLY_ENV, None)
    else:
        out[POLL_ONLY_ENV] = '1'
    return out


def set_parent_death_signal(signum: int = signal.SIGTERM) -> bool:
    """Ask Linux for ``signum`` when the parent (thread) dies; return False where it cannot."""
    if not sys.platform.startswith('linux'):
        return False
    import ctypes
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(int(signum)), ctypes.c_ulong(0),
                          ctypes.c_ulong(0), ctypes.c_ulong(0)) == 0
    except (OSError, AttributeError):
        return False


def _alive(pid: int) -> bool:
    """Return True while process ``pid`` runs (a zombie, dead but not reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] not in ('Z', 'X')
    except (OSError, IndexError):
        return True


class ParentWatch:
    """
    What tells this process that its parent died (see the module docstring).

    ``parent``: the pid of ``CEVA_PARENT_PID``; ``first_ppid``: ``os.getppid()`` when the watch
    began; ``signalled``: True when Linux sends the parent-death signal; ``polling``: True when
    a daemon thread watches the parent.
    """

    def __init__(self, parent: int, signum: int, poll_only: bool):
        self.parent = parent
        self.signum = signum
        self.signalled = False if poll_only else set_parent_death_signal(signum)
        self.first_ppid = os.getppid()
        self.polling = False
        self.fired = False

    def parent_gone(self) -> bool:
        """Return True once the parent died (this process was handed to another parent)."""
        return os.getppid() != self.first_ppid or not _alive(self.parent)

    def fire(self) -> None:
        """Send this process its signal, once: its normal way out."""
        if not self.fired:
            self.fired = True
            os.kill(os.getpid(), self.signum)

    def _watch(self) -> None:
        while not self.parent_gone():
            time.sleep(POLL_S)
        self.fire()

    def start(self) -> 'ParentWatch':
        """Fire at once if the parent is gone already; else watch it unless Linux signals."""
        if self.parent_gone():
            self.fire()
        elif not self.signalled:
            self.polling = True
            threading.Thread(target=self._watch, name='ceva-parent-watch',
                             daemon=True).start()
        return self


def tie_to_parent(signum: int = signal.SIGTERM) -> Optional[ParentWatch]:
    """
    End this process with ``signum`` when the process that started it dies.

    Does nothing (returns None) without ``CEVA_PARENT_PID``. Call it before anything that must
    not outlive the parent starts; the signal's handler is the process's normal shutdown (the
    default action, terminate, until the process installs one).
    """
    text = os.environ.get(PARENT_PID_ENV, '').strip()
    if not text.isdigit() or int(text) <= 1:
        return None
    return ParentWatch(int(text), signum, os.environ.get(POLL_ONLY_ENV) == '1').start()
