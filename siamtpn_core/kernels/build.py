"""Compile a kernel's C source into a shared library in the cache, once per source and compiler."""
import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile

from ..cache import cache_root
from ..errors import KernelUnavailableError

FLAGS = ('-O2', '-std=c11', '-fPIC', '-shared', '-mavx512f', '-mavx512bw', '-mavx512vl', '-mavx512bf16',
         '-mfma', '-mamx-tile', '-mamx-bf16')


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


def load_library(source: pathlib.Path) -> ctypes.CDLL:
    """Load the compiled `source`, building it into the cache if no build of it and the compiler exists."""
    compiler = _compiler()
    version = subprocess.run([compiler, '--version'], capture_output=True, text=True).stdout
    key = hashlib.sha256(source.read_bytes() + ' '.join(FLAGS).encode() + version.encode()).hexdigest()
    target = cache_root() / 'kernels' / f'{source.stem}-{key[:16]}.so'
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, staging = tempfile.mkstemp(suffix='.so', dir=target.parent)
        os.close(handle)
        try:
            result = subprocess.run([compiler, *FLAGS, '-o', staging, str(source), '-lm', '-lpthread'],
                                    capture_output=True, text=True)
            if result.returncode != 0:
                raise KernelUnavailableError(
                    f'compiling {source.name} failed:\n{result.stderr.strip()[-2000:]}')
            os.replace(staging, target)
        finally:
            if os.path.exists(staging):
                os.unlink(staging)
    return ctypes.CDLL(str(target))
