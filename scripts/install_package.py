"""Install this ament_python package into a prefix the way colcon does (setup.py install).

The previous installation's files (from its record) are removed first so that no stale module
survives a rename.
"""
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main(prefix: str) -> int:
    """Reinstall into `prefix`; executables land in `prefix`/lib/siamtpn_ros."""
    record = pathlib.Path(prefix, '.siamtpn_stamps', 'install_record.txt')
    if record.exists():
        for line in record.read_text().splitlines():
            path = pathlib.Path(line)
            if not path.is_dir():
                path.unlink(missing_ok=True)
    record.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as build:
        cmd = [sys.executable, 'setup.py', '-q', 'egg_info', '--egg-base', build,
               'build', '--build-base', f'{build}/build',
               'install', '--prefix', prefix, '--record', str(record),
               '--single-version-externally-managed']
        result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        print(result.stdout, result.stderr, sep='\n', file=sys.stderr)
        return result.returncode
    installed = record.read_text().splitlines()
    print(f'installed siamtpn_ros: {len(installed)} files, executables in {prefix}/lib/siamtpn_ros')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
