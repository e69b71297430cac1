"""
The harness's launcher: start a layout's process groups the way ``ros2 run`` starts them.

Each group of the layout (:mod:`ceva_ros.nodes.registry`) becomes one process, ``python -m
ceva_ros.nodes.group NODES --ros-args --params-file <node>.yaml ... --params-file run.yaml -r
__ns:=NS`` (the run's file keyed by fully qualified node name, so that every node gets its own
values), with ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (LOCALHOST unless the caller's environment says
otherwise) and the run's ``ROS_DOMAIN_ID``. An external node's command gets the run's group
parameters (``Ts``, ``lockstep``, ``start_at_s``) and the namespace. The groups start held
(``start_at_s`` -1); :func:`release` starts them all on one sample. Every process is tied to the
one that starts it (:mod:`ceva_ros.ros.parentwatch`): it ends when that one dies, however.
"""

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ceva_ros.nodes.registry import GROUP_EXECUTABLES, group_name, NODES
from ceva_ros.ros.environment import apply_defaults, config_dir
from ceva_ros.ros.parentwatch import child_env

#: Seconds the processes of a run have to stop on SIGINT before they are killed.
STOP_GRACE_S = 10.0

#: A line of a ROS logger (``[INFO] [stamp] [name]: ...``): not what a dead process said.
_ROS_LOG_LINE = re.compile(r'^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[')


def ros_env(domain_id: Optional[int] = None) -> Dict[str, str]:
    """Environment of a bench process: LOCALHOST discovery by default, the run's domain id."""
    env = dict(os.environ)
    apply_defaults(env)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    prefix = sys.prefix
    if prefix not in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(
            p for p in (prefix, env.get('AMENT_PREFIX_PATH', '')) if p)
    src = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env['PYTHONPATH'] = os.pathsep.join(p for p in (src, env.get('PYTHONPATH', '')) if p)
    return env


def clean_shared_memory() -> bool:
    """
    Remove Fast DDS shared-memory ports and segments that no live process holds.

    A process killed with SIGKILL leaves its shared-memory ports and segments behind, and
    they pile up in ``/dev/shm`` run after run. ``fastdds shm clean`` (the Fast DDS tool, on
    ``PATH`` in a ROS 2 install, in the venv's ``bin`` here) removes only what no running
    process has locked. (It does not prevent every case of a restarted process that some wires
    never reach: docs/faults.md.) Returns False when the tool is missing or failed (never
    raises).
    """
    import shutil
    tool = shutil.which('fastdds') or os.path.join(sys.prefix, 'bin', 'fastdds')
    if not os.path.exists(tool):
        return False
    try:
        return subprocess.run([tool, 'shm', 'clean'], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def fqn(namespace: str, node: str) -> str:
    """Fully qualified node name."""
    ns = namespace.rstrip('/')
    return f'{ns}/{node}' if ns else f'/{node}'


def params_yaml(namespace: str, values: Dict[str, Dict[str, Any]]) -> str:
    """Return a params file keyed by fully qualified node name (``values``: node -> values)."""
    from ceva_ros.ros.params import parameter_lines, yaml_value
    lines = ['# ceva_ros harness: parameters of one run, by node']
    for node, vals in values.items():
        lines.append(f'{fqn(namespace, node)}:')
        lines.append('  ros__parameters:')
        lines += parameter_lines((name, yaml_value(v), None) for name, v in vals.items())
    return '\n'.join(lines) + '\n'


class Processes:
    """The processes of one run: start, watch, stop (SIGINT, then SIGKILL after a wait)."""

    def __init__(self, domain_id: Optional[int], log=None):
        self.env = ros_env(domain_id)
        self.procs: List[Tuple[str, subprocess.Popen]] = []
        self.log = log or (lambda text: None)
        self._dir = tempfile.TemporaryDirectory(prefix='ceva-run-')

    def write_params(self, namespace: str, values: Dict[str, Dict[str, Any]],
                     name: str = 'run.yaml') -> str:
        """Write a params file of the run (default: the run's own); returns its path."""
        path = os.path.join(self._dir.name, name)
        with open(path, 'w') as f:
            f.write(params_yaml(namespace, values))
        if name == 'run.yaml':
            self.run_yaml = path
        return path

    def start_group(self, names: Sequence[str], run_yaml: str, namespace: str,
                    prefix: Sequence[str] = (), extra: Sequence[str] = (),
                    duplicate_check: bool = False) -> None:
        """
        Start one process group (the nodes' own params files, then the run's, ``extra``).

        The run's namespace is fresh, so the group's probe for a running duplicate of its nodes
        (:mod:`ceva_ros.ros.duplicates`, up to 1.5 s at start) is skipped unless
        ``duplicate_check`` (a restart: a dead predecessor does not count, a live one refuses).
        """
        cmd = list(prefix) + [sys.executable, '-m', 'ceva_ros.nodes.group', ','.join(names),
                              '--ros-args']
        cfg = config_dir()
        for stem in dict.fromkeys(NODES[n].params_file for n in names):
            cmd += ['--params-file', os.path.join(cfg, stem)]
        cmd += ['--params-file', run_yaml, '-r', f'__ns:={namespace}', *extra]
        exe = group_name(names)  # (hardware, microautobox: the paper's two sides)
        self.start(','.join(names), cmd, f'process group {",".join(names)}' +
                   (f' ({exe})' if exe in GROUP_EXECUTABLES and len(names) > 1 else ''),
                   env=None if duplicate_check else {'CEVA_DUPLICATE_CHECK_S': '0'})

    def process(self, label: str):
        """Return the running process started as ``label`` (a group's ``a,b,c``, an external)."""
        for lab, p in self.procs:
            if lab == label and p.poll() is None:
                return p
        return None

    def start_external(self, name: str, command: Sequence[str], run_yaml: str,
                       namespace: str) -> None:
        """Start a user's node that takes the place of bench node ``name``."""
        cmd = list(command) + ['--ros-args', '--params-file', run_yaml,
                               '-r', f'__ns:={namespace}']
        self.start(name, cmd, f'external node {name}')

    def start(self, label: str, cmd: List[str], title: Optional[str] = None,
              env: Optional[dict] = None) -> None:
        """
        Start one process (its stderr goes to a file: a pipe nobody reads would fill).

        ``title`` names the process in what :meth:`dead` says (default: ``label``). The process
        is tied to this one (:func:`ceva_ros.ros.parentwatch.child_env`); ``env`` adds to its
        environment.
        """
        self.log(f'start {label}')
        n = len(self.procs)
        err = open(os.path.join(self._dir.name, f'{n}.stderr'), 'w')
        try:
            p = subprocess.Popen(cmd, env=child_env(dict(self.env or os.environ, **(env or {}))),
                                 stdout=subprocess.DEVNULL,
                                 stderr=err)
        finally:
            err.close()
        p.stderr_path = err.name
        p.title = title or label
        self.procs.append((label, p))

    def stderr_tail(self, p, n: int = 500) -> str:
        """Return the end of a process's stderr."""
        try:
            with open(p.stderr_path) as f:
                return f.read()[-n:].strip()
        except OSError:
            return ''

    def last_words(self, p) -> str:
        """Return the last line a process wrote to stderr that is not a ROS log line ('')."""
        for line in reversed(self.stderr_tail(p, 2000).splitlines()):
            line = ' '.join(line.split())
            if line and not _ROS_LOG_LINE.match(line):
                return line[:300]
        return ''

    def dead(self) -> List[str]:
        """
        Return one line for each process that exited and was not killed on purpose.

        ``process group NODES (NAME) exited with status S`` (a signal: ``-9 (SIGKILL)``), then
        what the process said last on stderr, if anything but ROS log lines.
        """
        out = []
        for label, p in self.procs:
            if p.poll() is None or getattr(p, 'killed', False):
                continue
            said = self.last_words(p)
            out.append(f'{getattr(p, "title", label)} exited with status '
                       f'{exit_status(p.returncode)}' + (f': {said}' if said else ''))
        return out

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT to every process, then SIGKILL to those still there ``grace_s`` later."""
        for _, p in self.procs:
            if p.poll() is None:
                p.send_signal(2)
        end = time.monotonic() + grace_s
        for _, p in self.procs:
            try:
                p.wait(timeout=max(end - time.monotonic(), 0.0))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = []
        self._dir.cleanup()


def exit_status(returncode: int) -> str:
    """Return a process's exit status as text: ``2``, or ``-9 (SIGKILL)`` for a signal."""
    if returncode is not None and returncode < 0:
        try:
            return f'{returncode} ({signal.Signals(-returncode).name})'
        except ValueError:
            return f'{returncode} (signal {-returncode})'
    return str(returncode)


def release(node, executor, targets: Sequence[str], value: float, timeout_s: float,
            optional: Sequence[str] = ()) -> List[str]:
    """
    Set ``start_at_s`` = ``value`` on the nodes ``targets`` (FQNs): their parameter services.

    Returns the targets that did not accept it (``optional`` ones are not waited for).
    """
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from ceva_ros.ros.timesource import spin_until
    param = ParameterMsg(name='start_at_s', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))
    clients = {t: node.create_client(SetParameters, f'{t}/set_parameters')
               for t in list(targets) + list(optional)}
    try:
        spin_until(executor, lambda: all(clients[t].service_is_ready() for t in targets),
                   timeout_s)
        futures = {}
        for t, c in clients.items():
            if c.service_is_ready():
                futures[t] = c.call_async(SetParameters.Request(parameters=[param]))
        end = time.monotonic() + timeout_s
        spin_until(executor, lambda: all(f.done() for f in futures.values()),
                   max(end - time.monotonic(), 0.1))
        failed = []
        for t in targets:
            f = futures.get(t)
            if f is None or not f.done() or f.result() is None or \
                    not all(r.successful for r in f.result().results):
                failed.append(t)
        return failed
    finally:
        for c in clients.values():
            node.destroy_client(c)
