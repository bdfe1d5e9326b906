"""sensor_msgs Image / CompressedImage read straight from their serialised (CDR) bytes.

rclpy turns a received Image into Python objects field by field, copying the pixel buffer into an
array (~2.6 ms and the GIL for a 1280x720 frame). The tracker takes frames as raw bytes instead and
reads them here: the header and sizes are parsed, the pixels stay a view into the received buffer.
"""
import struct
from dataclasses import dataclass

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from .image_conversion import ImageConversionError


@dataclass(frozen=True)
class RawImage:
    """The fields of a sensor_msgs/Image; `data` is a memoryview into the received bytes."""

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: bool
    step: int
    data: memoryview


@dataclass(frozen=True)
class RawCompressedImage:
    """The fields of a sensor_msgs/CompressedImage; `data` is a memoryview."""

    header: Header
    format: str
    data: memoryview


class _Reader:
    """XCDR1 reader: 4-byte encapsulation header, then fields aligned to their size."""

    def __init__(self, raw: bytes) -> None:
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ImageConversionError('not a CDR-serialised message')
        self.view = memoryview(raw)
        self.order = '<' if raw[1] == 1 else '>'
        self.pos = 4

    def _take(self, size: int, align: int = 1) -> memoryview:
        self.pos += (-(self.pos - 4)) % align
        end = self.pos + size
        if end > len(self.view):
            raise ImageConversionError(f'message truncated: {len(self.view)} bytes, field needs {end}')
        chunk = self.view[self.pos:end]
        self.pos = end
        return chunk

    def uint32(self) -> int:
        return struct.unpack(self.order + 'I', self._take(4, 4))[0]

    def int32(self) -> int:
        return struct.unpack(self.order + 'i', self._take(4, 4))[0]

    def uint8(self) -> int:
        return self._take(1)[0]

    def string(self) -> str:
        length = self.uint32()
        return bytes(self._take(length)).rstrip(b'\0').decode('utf-8', errors='replace')

    def octets(self) -> memoryview:
        return self._take(self.uint32())

    def header(self) -> Header:
        sec, nanosec = self.int32(), self.uint32()
        return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=self.string())


def parse_image(raw: bytes) -> RawImage:
    """Read a serialised sensor_msgs/Image; ImageConversionError when the bytes are not one."""
    r = _Reader(raw)
    header = r.header()
    height, width = r.uint32(), r.uint32()
    encoding = r.string()
    is_bigendian = bool(r.uint8())
    step = r.uint32()
    return RawImage(header, height, width, encoding, is_bigendian, step, r.octets())


def parse_compressed(raw: bytes) -> RawCompressedImage:
    """Read a serialised sensor_msgs/CompressedImage."""
    r = _Reader(raw)
    header = r.header()
    fmt = r.string()
    return RawCompressedImage(header, fmt, r.octets())
