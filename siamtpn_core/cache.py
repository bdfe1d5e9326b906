"""Where exported graphs, compiled models and built kernels are cached."""
import os
import pathlib


def cache_root() -> pathlib.Path:
    """`$SIAMTPN_CACHE`, or ~/.cache/siamtpn_ros."""
    return pathlib.Path(os.environ.get('SIAMTPN_CACHE', pathlib.Path.home() / '.cache' / 'siamtpn_ros'))
