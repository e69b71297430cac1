"""
``ceva-bench run --live PORT``: the run served to Foxglove from its own records.

A plain ``websockets`` client (subprotocol ``foxglove.sdk.v1``) receives ``advertise``,
subscribes and checks that what arrives is what the run recorded; the command refuses a taken
port (and one out of range) in one line before anything starts.
"""

import asyncio
import json
import os
import socket
import struct
import subprocess
import sys
import threading

import pytest
from waiting import poll as wait_for  # noqa: I100 (the tests' own helper)

pytest.importorskip('foxglove')
pytest.importorskip('websockets')

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = '63'

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, '-m', 'ceva_ros.cli']


def free_port() -> int:
    """Return a port nothing listens on now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Client:
    """A Foxglove WebSocket client in a thread: subscribes to ``topics``, keeps the messages."""

    def __init__(self, url: str, topics):
        self.url = url
        self.wanted = set(topics)
        self.channels = {}  # topic -> advertised channel
        self.subscribed = set()
        self.messages = {t: [] for t in topics}  # topic -> [(log_time, dict)]
        self.error = None
        self.stop = False
        self.thread = threading.Thread(target=self._main, daemon=True)
        self.thread.start()

    def _main(self):
        try:
            asyncio.run(self._run())
        except Exception as exc:  # reported by the test
            self.error = exc

    async def _run(self):
        import websockets
        async with websockets.connect(self.url, subprotocols=['foxglove.sdk.v1'],
                                      max_size=None) as ws:
            subs = {}
            while not self.stop:
                try:
                    m = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(m, str):
                    msg = json.loads(m)
                    if msg.get('op') != 'advertise':
                        continue
                    req = []
                    for ch in msg['channels']:
                        self.channels[ch['topic']] = ch
                        if ch['topic'] in self.wanted:
                            sid = len(subs) + 1
                            subs[sid] = ch['topic']
                            req.append({'id': sid, 'channelId': ch['id']})
                    if req:
                        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': req}))
                        self.subscribed.update(subs.values())
                elif m[0] == 1:  # message data: op, subscription id, log time, payload
                    _, sid, log_time = struct.unpack_from('<BIQ', m)
                    self.messages[subs[sid]].append((log_time, json.loads(m[13:])))

    def close(self):
        self.stop = True
        self.thread.join(5)


def test_live_view_serves_the_recorded_lift_lockstep_one():
    """Lockstep ``one``: every lift sample, as recorded; every change of K and b_hat."""
    from ceva_ros.core.bench import Scenario
    from ceva_ros.harness import Graph
    from ceva_ros.harness.live import LiveView
    sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='paper-sensorless')
    wanted = ('/ceva/valve/state', '/ceva/laser/lift', '/ceva/identifier/b_hat',
              '/ceva/controller/status')
    with LiveView(0) as view, Graph(sc, mode='lockstep', groups='one', domain_id=63) as g:
        client = Client(view.url, wanted)
        try:
            assert wait_for(lambda: all(v.channel.has_sinks() for v in view.views
                                        if v.channel.topic() in wanted), 10.0), \
                (client.error, client.channels.keys())
            assert set(wanted) <= set(view.topics())
            g.run(live=view)
            last = g.k0 + g.samples_run - 1
            assert wait_for(lambda: client.messages['/ceva/valve/state']
                            and client.messages['/ceva/valve/state'][-1][1]['k'] >= last
                            and client.messages['/ceva/laser/lift'][-1][1]['k'] >= last,
                            10.0), client.error
            data = g.data()
        finally:
            client.close()
    ts_ns = int(round(sc.sample_time_s * 1e9))
    lift = client.messages['/ceva/valve/state']
    assert [m['k'] for _, m in lift] == list(range(g.k0, last + 1))  # every sample, in order
    for log_time, m in lift:
        assert log_time == m['k'] * ts_ns  # lockstep: the sample time
        assert abs(m['lift'] - data['valve_state'][m['k']][0][0]) <= 1e-12
        assert abs(m['velocity'] - data['valve_state'][m['k']][1][0]) <= 1e-12
    assert max(m['lift'] for _, m in lift) > 1e-3  # the valve opened
    for _, m in client.messages['/ceva/laser/lift']:
        assert abs(m['lift'] - data['laser_lift'][m['k']][0][0]) <= 1e-12
    # every sample at which b_hat (or K) changed is there, with its value
    got = {m['k']: m['b_hat'] for _, m in client.messages['/ceva/identifier/b_hat']}
    b = data['b_hat']
    changes = [k for k in sorted(b) if k - 1 in b and b[k][0][0] != b[k - 1][0][0]]
    assert changes
    assert all(got.get(k) == b[k][0][0] for k in changes)
    got_k = {m['k']: m['K'] for _, m in client.messages['/ceva/controller/status']}
    st = data['controller_status']
    assert all(got_k.get(k) == st[k][0][0] for k in sorted(st)
               if k - 1 in st and st[k][0][0] != st[k - 1][0][0])


def test_live_cli_bench_layout_matches_the_offline_bench():
    """``run --live`` with two group processes: the lift from their logs, as the offline bench."""
    from ceva_ros.core.bench import Bench, Scenario
    port = free_port()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID='63')
    p = subprocess.Popen(CLI + ['run', '--mode', 'lockstep', '--groups', 'bench', '--cycles', '2',
                                '--oil-temp', '-3', '--live', str(port), '--live-hold', '60'],
                         cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True)
    reader.start()
    client = None
    try:
        url = f'ws://127.0.0.1:{port}'
        assert wait_for(lambda: any(url in line for line in lines) or p.poll() is not None,
                        30.0), lines
        assert p.poll() is None, ''.join(lines)
        client = Client(url, ('/ceva/valve/state',))
        assert wait_for(lambda: any('serving' in line for line in lines)
                        or p.poll() is not None, 120.0), ''.join(lines)
        assert p.poll() is None, ''.join(lines)
        sc = Scenario(oil_temp_c=-3.0, cycles=2, controller='paper-sensorless')
        bench = Bench(sc)
        bench.run()
        lift = {r['k']: r['lift'] for r in bench.trace}  # lockstep: wire k = the bench's k
        last = max(lift)
        msgs = client.messages['/ceva/valve/state']
        assert wait_for(lambda: msgs and msgs[-1][1]['k'] >= last, 20.0), client.error
        compared = [m for _, m in msgs if m['k'] in lift]
        assert len(compared) > 100
        for m in compared:
            assert abs(m['lift'] - lift[m['k']]) <= 1e-12
    finally:
        if client is not None:
            client.close()
        if p.poll() is None:
            p.send_signal(2)
        rc = p.wait(timeout=30)
    assert rc == 0, ''.join(lines)


def test_live_port_in_use_is_refused_before_anything_starts():
    """A taken port: one line naming it, exit 2, no process started; out of range alike."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(CLI + ['run', '--cycles', '2', '--live', str(port)], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f'ceva-bench run: --live {port}: port in use')
    assert r.stdout == ''
    r = subprocess.run(CLI + ['run', '--live', '70000'], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ['ceva-bench run: --live 70000: not a port (1-65535)']


def test_layout_file_plots_served_channels():
    """config/foxglove-layout.json: every path names a served topic and one of its fields."""
    from ceva_ros.harness.live import EVENTS, VIEWS
    with open(os.path.join(ROOT, 'config', 'foxglove-layout.json')) as f:
        layout = json.load(f)
    fields = {f'/ceva/{name}': set(names) for name, _key, names, _p, _t in VIEWS}
    for name, _key, _text in EVENTS:
        fields[f'/ceva/{name}'] = set()
    paths = [p['value'] for c in layout['configById'].values() for p in c.get('paths', ())]
    assert len(paths) >= 10
    for path in paths:
        topic, field = path.rsplit('.', 1)
        assert field in fields[topic], path
    for c in layout['configById'].values():
        if 'topicPath' in c:
            assert c['topicPath'] in fields
