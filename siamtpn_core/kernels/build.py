"""Compile a kernel's C source into a shared library in the cache, once per source, flags and compiler."""
import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile
from typing import Sequence

from ..cache import cache_root
from ..errors import KernelUnavailableError


def cpu_flags() -> set:
    """Return the CPU feature flags Linux reports (empty where /proc/cpuinfo is unreadable)."""
    try:
        text = pathlib.Path('/proc/cpuinfo').read_text()
    except OSError:
        return set()
    for row in text.splitlines():
        if row.startswith('flags'):
            return set(row.split(':', 1)[1].split())
    return set()


def _compiler() -> str:
    compiler = os.environ.get('CC') or shutil.which('cc') or shutil.which('gcc')
    if not compiler:
        raise KernelUnavailableError('compiling a kernel needs a C compiler (cc or gcc, or $CC)')
    return compiler


def load_library(source: pathlib.Path, flags: Sequence[str]) -> ctypes.CDLL:
    """Load `source` compiled with `flags`, building it into the cache if no such build exists."""
    compiler = _compiler()
    version = subprocess.run([compiler, '--version'], capture_output=True, text=True).stdout
    headers = b''.join(h.read_bytes() for h in sorted(source.parent.glob('*.h')))  # what it may include
    text = source.read_bytes() + headers + ' '.join(flags).encode() + version.encode()
    key = hashlib.sha256(text).hexdigest()
    target = cache_root() / 'kernels' / f'{source.stem}-{key[:16]}.so'
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, staging = tempfile.mkstemp(suffix='.so', dir=target.parent)
        os.close(handle)
        try:
            result = subprocess.run([compiler, *flags, '-o', staging, str(source), '-lm', '-lpthread'],
                                    capture_output=True, text=True)
            if result.returncode != 0:
                raise KernelUnavailableError(
                    f'compiling {source.name} failed:\n{result.stderr.strip()[-2000:]}')
            os.replace(staging, target)
        finally:
            if os.path.exists(staging):
                os.unlink(staging)
    return ctypes.CDLL(str(target))
