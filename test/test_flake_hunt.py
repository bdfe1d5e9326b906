"""scripts/flake_hunt.sh and its summary: failed runs per test, the first failure, the busy loop gone."""
import os
import pathlib
import subprocess
import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / 'scripts'))
import flake_hunt_summary  # noqa: E402 (from scripts/)

CASE = '<testcase classname="test.test_readme_commands" name="{name}" time="1.0">{body}</testcase>'


def _run(folder: pathlib.Path, number: int, mode: str, cases: str) -> None:
    (folder / f'run-{number}-{mode}.xml').write_text(
        f'<?xml version="1.0"?><testsuites><testsuite name="pytest">{cases}</testsuite></testsuites>')


def test_the_summary_counts_failed_runs_per_test_and_names_the_first_failure(tmp_path):
    ok, flaky = CASE.format(name='test_ok', body=''), 'test_flaky'
    _run(tmp_path, 1, 'idle', ok + CASE.format(name=flaky, body=''))
    late = '<failure message="AssertionError: late">x</failure>'
    _run(tmp_path, 2, 'busy', ok + CASE.format(name=flaky, body=late))
    _run(tmp_path, 3, 'idle', ok + CASE.format(name=flaky, body='<error message="failed on setup">y</error>'))
    _run(tmp_path, 4, 'busy', ok + CASE.format(name=flaky, body=''))
    lines, failed = flake_hunt_summary.summarise(tmp_path)
    assert failed == 1
    assert lines[0].endswith('2 tests, 1 failed at least once') and '4 run(s) (2 idle, 2 busy)' in lines[0]
    assert lines[1] == 'FAILED 2/4 (idle 1/2, busy 1/2)  test/test_readme_commands.py::test_flaky'
    assert lines[2] == '    first: run 2 (busy): AssertionError: late'
    assert flake_hunt_summary.main(['summary', str(tmp_path)]) == 1
    assert flake_hunt_summary.main(['summary', str(tmp_path / 'absent')]) == 2


def test_the_hunt_runs_idle_then_busy_and_ends_its_busy_loop(tmp_path):
    tests = tmp_path / 'test_fake.py'
    tests.write_text('def test_passes():\n    pass\n\n\ndef test_fails():\n    raise RuntimeError("boom")\n')
    env = dict(os.environ, FLAKE_HUNT_DIR=str(tmp_path / 'hunt'))
    hunt = subprocess.Popen(['bash', str(ROOT / 'scripts' / 'flake_hunt.sh'), '2', '-p', 'no:launch_testing',
                             '-p', 'no:launch_ros', str(tests)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    output, _ = hunt.communicate(timeout=240)
    assert hunt.returncode == 1, output   # a test failed
    assert 'run 1/2 (idle): exit 1' in output and 'run 2/2 (busy): exit 1' in output, output
    assert 'FAILED 2/2 (idle 1/1, busy 1/1)' in output and 'RuntimeError: boom' in output, output
    loops = []
    for cmdline in pathlib.Path('/proc').glob('[0-9]*/cmdline'):
        try:
            if f'busy-loop\0{hunt.pid}\0' in cmdline.read_text():
                loops.append(cmdline.parent.name)
        except OSError:  # a process that ended meanwhile
            continue
    assert not loops, f'the busy loop outlived the hunt: pid {loops}'
