"""
A duplicate bench refuses to start: probe the graph for nodes of this process's names first.

Before the process runner builds its nodes it creates a bare, hidden node of another name
(``_ceva_probe_<pid>``, no global arguments) in the process's context and waits, at most
``CEVA_DUPLICATE_CHECK_S`` seconds (default 1.5; 0 skips the check), for the graph to show a
node of a name the process will take. It ends as soon as all those names are seen. Names alone
cannot tell a running node from a dead one still in discovery (a SIGKILLed predecessor stays
there until its lease runs out), so each one found is traced to its participant: the GID of
its ``/rosout`` publisher holds Fast DDS's GUID prefix, whose bytes 2-3 are the host id and
4-5 the low 16 bits of the process id. A node whose process on this host no longer exists (or
is a zombie) is a dead predecessor and does not count. Since discovery on loopback takes
0.02-2.7 s (measured), a process with no duplicate waits the whole budget, and a duplicate
discovered later than that is only named by the running nodes' ``duplicate_node`` fault.
"""

import os
import socket
import time
from typing import Dict, Iterable, Optional

DEFAULT_CHECK_S = 1.5
ENV = 'CEVA_DUPLICATE_CHECK_S'


def check_budget_s() -> float:
    """Return how long the probe may wait (``CEVA_DUPLICATE_CHECK_S``; 0 or less: no check)."""
    try:
        return float(os.environ.get(ENV, DEFAULT_CHECK_S))
    except ValueError:
        return DEFAULT_CHECK_S


def fqn(name: str, namespace: str) -> str:
    """Return ``/ns/name``."""
    return namespace.rstrip('/') + '/' + name


def expected_names(names: Iterable[str], argv) -> set:
    """
    Return the fully qualified names nodes ``names`` will take under the ROS arguments ``argv``.

    ``-r __ns:=NS`` (every node) and ``-r NODE:__ns:=NS`` / ``-r NODE:__node:=NEW`` (one node).
    """
    args = list(argv)
    args = args[args.index('--ros-args') + 1:] if '--ros-args' in args else []
    ns, own_ns, own_name = '/', {}, {}
    for i, a in enumerate(args[:-1]):
        if a not in ('-r', '--remap') or ':=' not in args[i + 1]:
            continue
        key, _, value = args[i + 1].partition(':=')
        node, _, key = key.rpartition(':')
        if key == '__ns':
            if node:
                own_ns[node] = value
            else:
                ns = value
        elif key == '__node' and node:
            own_name[node] = value
    return {fqn(own_name.get(n, n), own_ns.get(n, ns)) for n in names}


def _alive(pid16: int) -> Optional[int]:
    """Return a live (not zombie) process of this host whose pid ends in ``pid16``, or None."""
    try:
        with open('/proc/sys/kernel/pid_max') as f:
            pid_max = int(f.read())
    except (OSError, ValueError):
        pid_max = 1 << 22
    for pid in range(pid16, pid_max + 1, 1 << 16):
        if pid == os.getpid() or pid == 0:
            continue
        try:
            with open(f'/proc/{pid}/stat') as f:
                state = f.read().rpartition(')')[2].split()[0]
        except (OSError, IndexError):
            continue
        if state not in ('Z', 'X'):
            return pid
    return None


def process_of(prefix: bytes, own_host: bytes, this_process: bool = True) -> Optional[str]:
    """
    Return the live process behind a Fast DDS GUID prefix, said for a user (None: it is dead).

    ``prefix``: the first 12 bytes of an endpoint GID (vendor, host id, pid, ...);
    ``own_host``: this host's id (bytes 2-3 of a GID of this process). A participant of another
    host cannot be traced: it counts as live, named by its GUID prefix. ``this_process``: a
    participant of this process's pid is this process, alive (False: the start-up probe, run
    before this process has nodes of its own, takes it for a dead predecessor whose pid ends
    alike).
    """
    if prefix[2:4] != own_host:
        return f'participant GID {prefix.hex()} on another host'
    pid16 = prefix[4] | prefix[5] << 8
    if this_process and pid16 == os.getpid() & 0xFFFF:  # (a node of this process: alive)
        return f'pid {os.getpid()} (this process)'
    pid = _alive(pid16)
    return None if pid is None else f'pid {pid} on host {socket.gethostname()}'


class _Probe:
    def __init__(self, context):
        import rclpy
        self.name = f'_ceva_probe_{os.getpid()}'
        self.node = rclpy.create_node(self.name, context=context, enable_rosout=False,
                                      start_parameter_services=False,
                                      use_global_arguments=False)
        self.host = None

    def own_host(self) -> Optional[bytes]:
        if self.host is None:
            for i in self.node.get_publishers_info_by_topic('/parameter_events'):
                if i.node_name == self.name:
                    self.host = bytes(i.endpoint_gid)[2:4]
        return self.host

    def gids(self, name: str, namespace: str) -> list:
        infos = [i for i in self.node.get_publishers_info_by_topic('/rosout')
                 if i.node_name == name and i.node_namespace == namespace]
        if not infos:
            try:
                topics = self.node.get_publisher_names_and_types_by_node(name, namespace)
            except Exception:  # (the node left the graph meanwhile)
                topics = []
            for topic, _ in topics:
                infos = [i for i in self.node.get_publishers_info_by_topic(topic)
                         if i.node_name == name and i.node_namespace == namespace]
                if infos:
                    break
        return sorted({bytes(i.endpoint_gid)[:12] for i in infos})

    def classify(self, name: str, namespace: str) -> Optional[list]:
        """Return descriptions of the live processes behind a node name (None: not known yet)."""
        gids = self.gids(name, namespace)
        host = self.own_host()
        if not gids or host is None:
            return None
        return [who for who in (process_of(g, host, this_process=False) for g in gids)
                if who is not None]

    def destroy(self) -> None:
        self.node.destroy_node()


def find_running(context, expected: Optional[set], budget_s: float) -> Dict[str, str]:
    """
    Return fully qualified node name -> the live other process that runs it (empty: none).

    ``expected``: the names this process will take (None: unknown, every name seen is
    traced after the whole budget). Ends early once every expected name is seen and traced.
    """
    probe = _Probe(context)
    try:
        deadline = time.monotonic() + budget_s
        known: Dict[str, Optional[list]] = {}
        while True:
            last = time.monotonic() >= deadline
            names = [(n, ns) for n, ns in probe.node.get_node_names_and_namespaces()
                     if n != probe.name]
            for n, ns in names:
                q = fqn(n, ns)
                wanted = q in expected if expected is not None else last
                if not wanted:
                    continue
                if known.get(q) is None:
                    known[q] = probe.classify(n, ns)
            if expected is not None and expected and all(known.get(q) is not None
                                                         for q in expected):
                break
            if last:
                break
            time.sleep(0.02)
        out = {}
        for q, live in sorted(known.items()):
            if live is None:
                out[q] = 'its process not traceable through the graph yet'
            elif live:
                out[q] = ', '.join(live)
        return out
    finally:
        probe.destroy()


def refusal(prog: str, running: Dict[str, str]) -> str:
    """Return the one error line of a refused start (the names grouped by their process)."""
    by: Dict[str, list] = {}
    for q, who in running.items():
        by.setdefault(who, []).append(q)
    what = '; '.join(f'{", ".join(qs)} run{"s" if len(qs) == 1 else ""} already '
                     f'(another process: {who})' for who, qs in by.items())
    return f'{prog}: error: duplicate_node: {what}; refusing to start'


def _own_host(node) -> Optional[bytes]:
    """Return this host's id (bytes 2-3 of a GID of ``node``'s own publishers), or None."""
    for topic in ('/rosout', '/parameter_events'):
        for i in node.get_publishers_info_by_topic(topic):
            if i.node_name == node.get_name() and i.node_namespace == node.get_namespace():
                return bytes(i.endpoint_gid)[2:4]
    return None


def live_publishers(node, topic: str) -> int:
    """
    Return the publishers of ``topic`` whose processes live (a dead predecessor's do not count).

    A SIGKILLed process's writers stay in discovery until its participant's lease runs out
    (3 s with ``config/fastdds.xml``, else 20 s); traced to their processes by their GIDs
    (see the module docstring), those of a process of this host that no longer exists are
    left out at once. Writers of other hosts count as live.
    """
    infos = node.get_publishers_info_by_topic(topic)
    if len(infos) <= 1:
        return len(infos)
    host = _own_host(node)
    if host is None:
        return len(infos)
    return sum(1 for i in infos if process_of(bytes(i.endpoint_gid)[:12], host) is not None)


def live_nodes_named(node, name: str, namespace: str) -> int:
    """Return the nodes named ``namespace/name`` whose processes live (see live_publishers)."""
    seen = [(n, ns) for n, ns in node.get_node_names_and_namespaces()
            if n == name and ns == namespace]
    if len(seen) <= 1:
        return len(seen)
    host = _own_host(node)
    infos = [i for i in node.get_publishers_info_by_topic('/rosout')
             if i.node_name == name and i.node_namespace == namespace]
    if host is None or len(infos) < len(seen):  # (not every one traceable yet)
        return len(seen)
    return sum(1 for i in infos if process_of(bytes(i.endpoint_gid)[:12], host) is not None)
