"""Summarise a flake hunt (scripts/flake_hunt.sh): per test, how many runs failed and the first failure.

    python scripts/flake_hunt_summary.py FOLDER

FOLDER holds one junit XML per run, `run-<i>-<idle|busy>.xml`, as pytest's `--junitxml` writes it. A test
failed in a run when its testcase has a failure or an error (an error in set-up or teardown counts).
Exit status: 0 when no test failed in any run, 1 when one did, 2 when there is no run to read.
"""
import collections
import pathlib
import re
import sys
import xml.etree.ElementTree as ElementTree
from typing import Dict, List, Tuple

ROOT = pathlib.Path(__file__).resolve().parent.parent
RUN_FILE = re.compile(r'run-(\d+)-(idle|busy)\.xml$')
MESSAGE_CHARS = 600


def node_id(classname: str, name: str) -> str:
    """Return pytest's node id for a junit testcase (`test.test_x` + `name` -> `test/test_x.py::name`)."""
    parts = classname.split('.')
    for cut in range(len(parts), 0, -1):
        path = '/'.join(parts[:cut]) + '.py'
        if (ROOT / path).is_file():
            return '::'.join([path, *parts[cut:], name])
    return f'{classname}::{name}'


def first_message(problem: ElementTree.Element) -> str:
    """Return a failure's message on one line: the message attribute, else the text's last `E` lines."""
    text = problem.get('message') or ''
    if not text.strip():
        lines = [line[1:].strip() for line in (problem.text or '').splitlines() if line.startswith('E ')]
        text = ' / '.join(lines[-5:])
    text = ' '.join(text.split())
    return text if len(text) <= MESSAGE_CHARS else text[:MESSAGE_CHARS] + ' ...'


def read_runs(folder: pathlib.Path) -> List[Tuple[int, str, pathlib.Path]]:
    """Return (run number, mode, path) of each run's XML in `folder`, in run order."""
    runs = []
    for path in folder.glob('run-*.xml'):
        match = RUN_FILE.search(path.name)
        if match:
            runs.append((int(match.group(1)), match.group(2), path))
    return sorted(runs)


def summarise(folder: pathlib.Path) -> Tuple[List[str], int]:
    """Return the summary's lines and the number of tests that failed at least once."""
    runs = read_runs(folder)
    if not runs:
        return [f'no run-<i>-<mode>.xml in {folder}'], -1
    modes = collections.Counter(mode for _, mode, _ in runs)
    failed: Dict[str, Dict[str, int]] = collections.defaultdict(lambda: collections.Counter())
    first: Dict[str, str] = {}
    seen, skipped = set(), collections.Counter()
    for run, mode, path in runs:
        try:
            cases = ElementTree.parse(path).getroot().iter('testcase')
        except ElementTree.ParseError as exc:  # a run cut short (Ctrl-C) may leave no complete file
            print(f'{path.name}: unreadable ({exc}), left out', file=sys.stderr)
            continue
        for case in cases:
            test = node_id(case.get('classname', ''), case.get('name', ''))
            seen.add(test)
            problems = case.findall('failure') + case.findall('error')
            if problems:
                failed[test][mode] += 1
                first.setdefault(test, f'run {run} ({mode}): {first_message(problems[0])}')
            elif case.find('skipped') is not None:
                skipped[test] += 1
    lines = [f'flake hunt over {len(runs)} run(s) ({modes["idle"]} idle, {modes["busy"]} busy) in {folder}: '
             f'{len(seen)} tests, {len(failed)} failed at least once']
    for test in sorted(failed, key=lambda t: (-sum(failed[t].values()), t)):
        counts = failed[test]
        lines.append(f'FAILED {sum(counts.values())}/{len(runs)} (idle {counts["idle"]}/{modes["idle"]}, '
                     f'busy {counts["busy"]}/{modes["busy"]})  {test}')
        lines.append(f'    first: {first[test]}')
    always_skipped = sorted(t for t, n in skipped.items() if n == len(runs))
    if always_skipped:
        lines.append(f'skipped in every run: {len(always_skipped)} (' + ', '.join(always_skipped) + ')')
    return lines, len(failed)


def main(argv: List[str]) -> int:
    """Print the summary of the runs in argv[1]; see the module's docstring for the exit status."""
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    lines, count = summarise(pathlib.Path(argv[1]))
    print('\n'.join(lines))
    return 2 if count < 0 else int(count > 0)


if __name__ == '__main__':
    sys.exit(main(sys.argv))
