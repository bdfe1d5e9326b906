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
                 is_bigendian: bool = False) -> np.ndarray:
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


def compressed_to_rgb(fmt: str, data) -> np.ndarray:
    """JPEG/PNG bytes of a CompressedImage to RGB."""
    buffer = np.frombuffer(data, dtype=np.uint8)
    if buffer.size == 0:
        raise ImageConversionError('compressed image is empty')
    decoded = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    if decoded is None:
        raise ImageConversionError(f"cannot decode compressed image (format '{fmt}')")
    return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)


def rgb_to_bgr8_bytes(image: np.ndarray) -> bytes:
    """RGB array to the data of a bgr8 Image."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2BGR).tobytes()
