"""The bodies of the page's manual head commands.

    POST /api/manual  {"pan": 1, "tilt": 0, "zoom": 0}
    POST /api/centre  {"x": 500, "y": 180, "stamp": {"sec": 1765000000, "nanosec": 5000000}}

A manual command is how far each axis is pushed, from -1 to 1, in REP 103's senses: pan 1 turns left,
tilt 1 turns down, zoom 1 zooms in; all zero releases. The console turns it into rates. A centre
request is a pixel of a frame the page showed (camera pixels), to bring to the image centre.
"""
from typing import Tuple

from .target_body import BodyError, exact_fields, number_field, stamp_field

AXES = ('pan', 'tilt', 'zoom')
CENTRE_FIELDS = ('x', 'y', 'stamp')


def parse_manual(body: object) -> Tuple[float, float, float]:
    """Return (pan, tilt, zoom) in [-1, 1]; BodyError when `body` is not a manual command."""
    exact_fields(body, AXES)
    push = tuple(number_field(body, axis) for axis in AXES)
    outside = [f'{axis} {value:g}' for axis, value in zip(AXES, push) if abs(value) > 1]
    if outside:
        raise BodyError(f'pan, tilt and zoom must be in [-1, 1], got {", ".join(outside)}')
    return push


def parse_centre(body: object) -> Tuple[Tuple[float, float], Tuple[int, int]]:
    """Return ((x, y), (sec, nanosec)); BodyError when `body` is not a centre request."""
    exact_fields(body, CENTRE_FIELDS)
    return (number_field(body, 'x'), number_field(body, 'y')), stamp_field(body['stamp'])


__all__ = ['BodyError', 'parse_centre', 'parse_manual']
