"""The body of a target request from the page: a box in the camera frame's pixels and that frame's stamp.

    {"x": 410, "y": 230, "w": 60, "h": 120, "stamp": {"sec": 1765000000, "nanosec": 5000000}}

JSON gives integers for whole numbers; they become Python floats here, before any message is filled
(an int in a float64 field of an rclpy message serialises as garbage).
"""
import math
from typing import List, Sequence, Tuple

FIELDS = ('x', 'y', 'w', 'h', 'stamp')


class BodyError(ValueError):
    """The request body is not a target request; the message says what is wrong."""


def parse_target(body: object) -> Tuple[List[float], Tuple[int, int]]:
    """Return ([x, y, w, h] as floats, (sec, nanosec)); BodyError when `body` is not a target request."""
    exact_fields(body, FIELDS)
    box = [number_field(body, name) for name in ('x', 'y', 'w', 'h')]
    if box[2] <= 0 or box[3] <= 0:
        raise BodyError(f'w and h must be positive, got {box[2]:g} x {box[3]:g}')
    return box, stamp_field(body['stamp'])


def exact_fields(body: object, fields: Sequence[str]) -> None:
    """Raise BodyError unless `body` is a JSON object with exactly `fields`."""
    if not isinstance(body, dict):
        raise BodyError(f'expected a JSON object {{{", ".join(fields)}}}, got {json_type(body)}')
    unknown = sorted(set(body) - set(fields))
    missing = [name for name in fields if name not in body]
    if unknown or missing:
        raise BodyError(f'fields must be exactly {", ".join(fields)}'
                        + (f'; unknown: {", ".join(unknown)}' if unknown else '')
                        + (f'; missing: {", ".join(missing)}' if missing else ''))


def number_field(body: dict, name: str) -> float:
    """Return field `name` of `body` as a finite float; BodyError when it is not a finite number."""
    value = body[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BodyError(f"'{name}' must be a number, got {json_type(value)}")
    number = float(value)
    if not math.isfinite(number):
        raise BodyError(f"'{name}' must be finite, got {value}")
    return number


def stamp_field(stamp: object) -> Tuple[int, int]:
    """Return a frame stamp {sec, nanosec} as (sec, nanosec); BodyError when it is not one."""
    if not isinstance(stamp, dict) or set(stamp) != {'sec', 'nanosec'}:
        raise BodyError("'stamp' must be an object {sec, nanosec}: the stamp of the frame it was "
                        'drawn on')
    sec, nanosec = stamp['sec'], stamp['nanosec']
    for name, value in (('sec', sec), ('nanosec', nanosec)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise BodyError(f"'stamp.{name}' must be an integer, got {json_type(value)}")
    if not -2**31 <= sec < 2**31 or not 0 <= nanosec < 1_000_000_000:
        raise BodyError(f'stamp {sec}.{nanosec} out of range (sec: int32, nanosec: 0..999999999)')
    return sec, nanosec


def json_type(value: object) -> str:
    """Return the JSON name of a parsed value's type."""
    names = {bool: 'a boolean', int: 'an integer', float: 'a number', str: 'a string', list: 'an array',
             dict: 'an object', type(None): 'null'}
    return names.get(type(value), type(value).__name__)
