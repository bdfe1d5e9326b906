"""sensor_msgs Image / CompressedImage to RGB numpy arrays and back, without cv_bridge."""
from typing import Dict, Optional, Tuple

import cv2
import numpy as np

# encoding -> (channels, OpenCV conversion to RGB or None when already RGB)
_RAW_ENCODINGS: Dict[str, Tuple[int, Optional[int]]] = {
    'rgb8': (3, None),
    'bgr8': (3, cv2.COLOR_BGR2RGB),
    'mono8': (1, cv2.COLOR_GRAY2RGB),
    '8uc1': (1, cv2.COLOR_GRAY2RGB),
    'rgba8': (4, cv2.COLOR_RGBA2RGB),
    'bgra8': (4, cv2.COLOR_BGRA2RGB),
    '8uc3': (3, cv2.COLOR_BGR2RGB),
    'yuv422': (2, cv2.COLOR_YUV2RGB_UYVY),
    'uyvy': (2, cv2.COLOR_YUV2RGB_UYVY),
    'yuv422_yuy2': (2, cv2.COLOR_YUV2RGB_YUYV),
    'yuyv': (2, cv2.COLOR_YUV2RGB_YUYV),
}
SUPPORTED_ENCODINGS = tuple(sorted(_RAW_ENCODINGS))


class ImageConversionError(ValueError):
    """A message cannot be turned into an image; the message says why."""


def image_to_rgb(height: int, width: int, encoding: str, step: int, data,
                 is_bigendian: bool = False, max_pixels: int = 0) -> np.ndarray:
    """Raw image fields to an HxWx3 uint8 RGB array (a view when the input is rgb8 and unpadded).

    Every supported encoding has 8-bit channels, so `is_bigendian` (byte order within a channel)
    cannot change their meaning; wider encodings are refused as unsupported.
    """
    del is_bigendian  # see the docstring: no supported encoding has multi-byte channels
    enc = encoding.lower()
    if enc not in _RAW_ENCODINGS:
        raise ImageConversionError(
            f"unsupported encoding '{encoding}' (supported: {', '.join(SUPPORTED_ENCODINGS)})")
    if height <= 0 or width <= 0:
        raise ImageConversionError(f'image has zero size ({width}x{height})')
    check_pixel_count(width, height, max_pixels)
    channels, conversion = _RAW_ENCODINGS[enc]
    row_bytes = width * channels
    if channels == 2 and width % 2:
        raise ImageConversionError(f'{encoding} needs an even width (got {width})')
    if step < row_bytes:
        raise ImageConversionError(f'step {step} is smaller than width*channels = {row_bytes}')
    buffer = np.frombuffer(data, dtype=np.uint8)
    if buffer.size < step * (height - 1) + row_bytes:
        raise ImageConversionError(
            f'data has {buffer.size} bytes, expected step*height = {step * height} for {width}x{height}')
    rows = np.lib.stride_tricks.as_strided(buffer, shape=(height, row_bytes), strides=(step, 1))
    pixels = rows.reshape(height, width, channels) if channels > 1 else rows
    if conversion is None:
        return pixels
    return cv2.cvtColor(np.ascontiguousarray(pixels) if channels == 2 else pixels, conversion)


PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic); each carries the image size.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}


def _png_size(buffer: bytes) -> Tuple[int, int]:
    if len(buffer) < 33 or buffer[12:16] != b'IHDR':
        raise ImageConversionError('PNG without an IHDR header (truncated or corrupt)')
    if buffer[-8:-4] != b'IEND':
        raise ImageConversionError('PNG truncated: no IEND chunk at its end')
    return int.from_bytes(buffer[16:20], 'big'), int.from_bytes(buffer[20:24], 'big')


def _jpeg_size(buffer: bytes) -> Tuple[int, int]:
    if buffer.rstrip(b'\0')[-2:] != b'\xff\xd9':
        raise ImageConversionError('JPEG truncated: no end-of-image marker')
    pos = 2
    while pos + 4 <= len(buffer):
        if buffer[pos] != 0xFF:
            raise ImageConversionError(f'JPEG corrupt: no marker at byte {pos}')
        marker = buffer[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in _JPEG_STANDALONE:
            pos += 2
            continue
        length = int.from_bytes(buffer[pos + 2:pos + 4], 'big')
        if marker in _JPEG_SOF:
            if length < 8 or pos + 9 > len(buffer):
                break
            height = int.from_bytes(buffer[pos + 5:pos + 7], 'big')
            return int.from_bytes(buffer[pos + 7:pos + 9], 'big'), height
        if marker == 0xDA or length < 2:  # scan data before any frame header
            break
        pos += 2 + length
    raise ImageConversionError('JPEG without a frame header (truncated or corrupt)')


def compressed_size(data) -> Tuple[int, int]:
    """Width and height a JPEG or PNG declares in its header, read without decoding the pixels.

    Refuses other formats and payloads that are empty, cut short or carry no valid header.
    """
    buffer = bytes(data)
    if not buffer:
        raise ImageConversionError('compressed image is empty')
    if buffer.startswith(PNG_SIGNATURE):
        width, height = _png_size(buffer)
    elif buffer.startswith(b'\xff\xd8'):
        width, height = _jpeg_size(buffer)
    else:
        raise ImageConversionError('compressed image is neither JPEG nor PNG (unknown signature)')
    if width <= 0 or height <= 0:
        raise ImageConversionError(f'compressed image declares a zero size ({width}x{height})')
    return width, height


def check_pixel_count(width: int, height: int, max_pixels: int) -> None:
    """Refuse a frame of more than `max_pixels` pixels (0: no limit)."""
    if max_pixels and width * height > max_pixels:
        raise ImageConversionError(f'image of {width}x{height} = {width * height} pixels is above '
                                   f'max_image_pixels ({max_pixels})')


def compressed_to_rgb(fmt: str, data, max_pixels: int = 0) -> np.ndarray:
    """JPEG/PNG bytes of a CompressedImage to RGB; the declared size is checked before decoding."""
    width, height = compressed_size(data)
    check_pixel_count(width, height, max_pixels)
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        raise ImageConversionError(f"cannot decode compressed image (format '{fmt}')")
    if decoded.shape[:2] != (height, width):
        raise ImageConversionError(f'compressed image decoded to {decoded.shape[1]}x{decoded.shape[0]}, '
                                   f'its header says {width}x{height}')
    return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)


def rgb_to_bgr8_bytes(image: np.ndarray) -> bytes:
    """RGB array to the data of a bgr8 Image."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2BGR).tobytes()
