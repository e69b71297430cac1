"""``ceva-bench param list|get|set``: a running node's parameters through its services."""

import subprocess
import sys
import time

from ceva_ros import cli
import pytest

NS = '/param_cli'


@pytest.fixture(scope='module')
def controller():
    """Run a timing controller node in its own process, in the test's namespace."""
    p = subprocess.Popen([sys.executable, '-m', 'ceva_ros.nodes.timing_controller', '--ros-args',
                          '-r', f'__ns:={NS}', '-p', 'fallback:=hold'],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield p
    finally:
        p.terminate()
        p.wait(10)


def _param(capsys, *argv, timeout='20'):
    """Run ``ceva-bench param`` as a user does (its own process); return code, out, err."""
    r = subprocess.run([sys.executable, '-m', 'ceva_ros.cli', 'param', *argv, '--namespace',
                        NS, '--timeout', timeout], capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout, r.stderr


def test_list_get_and_set_through_the_node_s_services(controller, capsys):
    code, out, err = _param(capsys, 'get', 'timing_controller', 'fallback')
    assert code == 0 and out.strip() == "'hold'", err
    code, out, _ = _param(capsys, 'list', 'timing_controller')
    lines = out.splitlines()
    assert code == 0 and any(line.startswith('Ts = 0.001 (read-only)') for line in lines)
    assert any(line.startswith('input_timeout_s = 0.02 --') and 'allowed' in line
               for line in lines)
    code, out, _ = _param(capsys, 'set', 'timing_controller', 'input_timeout_s', '0.03')
    assert code == 0
    code, out, _ = _param(capsys, 'get', 'timing_controller', 'input_timeout_s')
    assert out.strip() == '0.03'


@pytest.mark.parametrize('argv, text', [
    (('set', 'timing_controller', 'input_timeout_s', '99'), 'out of range'),
    (('set', 'timing_controller', 'Ts', '0.002'), 'read-only'),
    (('get', 'timing_controller', 'nope'), 'has no parameter nope'),
])
def test_the_node_s_refusal_is_one_line(controller, capsys, argv, text):
    code, _, err = _param(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and text in lines[0], err


def test_no_such_node_and_usage_mistakes(capsys):
    t0 = time.monotonic()
    code, _, err = _param(capsys, 'get', 'nobody', 'x', timeout='1')
    assert code == 1 and 'no node /param_cli/nobody answers' in err
    assert time.monotonic() - t0 < 30
    assert cli.main(['param', 'set', 'timing_controller', 'x']) == 2
    assert 'give the parameter NAME and VALUE' in capsys.readouterr().err
