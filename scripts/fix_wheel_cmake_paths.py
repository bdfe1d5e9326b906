"""Rewrite the build-machine paths that some ROS wheels' CMake files name (/opt/python/cp311-cp311/...)."""
import pathlib
import re
import sys
import sysconfig

import numpy


def main(prefix: str) -> int:
    """Patch every CMake file under `prefix`/share; prints how many were changed."""
    replacements = [
        (re.compile(r'/opt/python/cp311-cp311/lib/python3\.11/site-packages/numpy/_core/include'),
         numpy.get_include()),
        (re.compile(r'/opt/python/cp311-cp311/include/python3\.11'), sysconfig.get_paths()['include']),
    ]
    changed = 0
    for path in pathlib.Path(prefix, 'share').glob('*/cmake/*.cmake'):
        text = path.read_text()
        new = text
        for pattern, value in replacements:
            new = pattern.sub(value, new)
        if new != text:
            path.write_text(new)
            changed += 1
    leftover = [str(p) for p in pathlib.Path(prefix, 'share').glob('*/cmake/*.cmake')
                if '/opt/python/' in p.read_text()]
    if leftover:
        print('still naming /opt/python:', *leftover, sep='\n  ', file=sys.stderr)
        return 1
    print(f'rewrote build-machine paths in {changed} CMake files')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
