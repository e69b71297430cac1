"""The code of docs/your-controller.md runs as written, and its example is the shipped one."""

import os
import re
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, 'docs', 'your-controller.md')


def _blocks(lang):
    text = open(DOC).read()
    return re.findall(rf'```{lang}\n(.*?)```', text, flags=re.S)


def test_the_tutorial_s_python_blocks_run_in_order():
    blocks = _blocks('python')
    assert len(blocks) == 3  # the class, its unit test, its offline run
    namespace = {'__name__': 'tutorial'}
    for code in blocks:
        exec(compile(code, DOC, 'exec'), namespace)  # noqa: S102 (the page's own code)
    assert namespace['PiTiming'].block == 'timing_controller'


def test_the_tutorial_s_class_is_examples_pi_timing():
    shipped = open(os.path.join(ROOT, 'examples', 'pi_timing.py')).read()
    assert _blocks('python')[0] == shipped


def test_the_tutorial_s_offline_command_runs():
    command = _blocks('bash')[0].replace('\\\n', ' ')
    argv = shlex.split(command)
    assert argv[0] == '.venv/bin/ceva-bench'
    r = subprocess.run([sys.executable, '-m', 'ceva_ros.cli'] + argv[1:], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in r.stdout.splitlines() if re.match(r'\s+\d+\s+-3\.0', line)]
    assert len(rows) == 10
    assert all(abs(float(row[2])) < 0.5 for row in rows[-4:])  # the opening error, ms
