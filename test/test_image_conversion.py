"""Image message fields to RGB without cv_bridge: every encoding, padding, byte order, bad input."""
import struct

import cv2
import numpy as np
import pytest

from siamtpn_ros.tracking.image_conversion import (compressed_size, compressed_to_rgb, image_to_rgb,
                                                   ImageConversionError)
from tracker_harness import encode, png_declaring

RGB = np.random.default_rng(4).integers(0, 256, (24, 32, 3), dtype=np.uint8)
RGB = cv2.GaussianBlur(RGB, (5, 5), 0)  # smooth content, so 4:2:2 chroma subsampling loses little


def _convert(msg) -> np.ndarray:
    return image_to_rgb(msg.height, msg.width, msg.encoding, msg.step, bytes(msg.data), msg.is_bigendian)


@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'rgba8', 'bgra8'])
@pytest.mark.parametrize('pad', [0, 5])
def test_colour_encodings_return_the_same_rgb(encoding, pad) -> None:
    np.testing.assert_array_equal(_convert(encode(RGB, encoding, pad)), RGB)


def test_unpadded_rgb8_is_a_view_not_a_copy() -> None:
    data = RGB.tobytes()
    out = image_to_rgb(24, 32, 'rgb8', 96, data)
    assert not out.flags.owndata and np.shares_memory(out, np.frombuffer(data, np.uint8))


@pytest.mark.parametrize('encoding', ['yuv422', 'yuyv'])
def test_packed_yuv_decodes_close_to_the_original(encoding) -> None:
    out = _convert(encode(RGB, encoding, 4))
    assert out.shape == RGB.shape
    assert np.abs(out.astype(int) - RGB).mean() < 6


def test_big_endian_flag_does_not_change_8_bit_encodings() -> None:
    msg = encode(RGB, 'bgr8')
    msg.is_bigendian = 1
    np.testing.assert_array_equal(_convert(msg), RGB)


@pytest.mark.parametrize('change, message', [
    (dict(encoding='16UC1'), "unsupported encoding '16UC1'"),
    (dict(width=0), 'zero size'),
    (dict(step=10), 'step 10 is smaller'),
    (dict(data=b'\0' * 100), 'data has 100 bytes'),
])
def test_malformed_fields_are_refused_with_a_reason(change, message) -> None:
    msg = encode(RGB, 'rgb8')
    for key, value in change.items():
        setattr(msg, key, value)
    with pytest.raises(ImageConversionError, match=message):
        _convert(msg)


def test_odd_width_yuv_is_refused() -> None:
    with pytest.raises(ImageConversionError, match='even width'):
        image_to_rgb(2, 3, 'yuv422', 6, b'\0' * 12)


def test_compressed_png_and_garbage() -> None:
    ok, png = cv2.imencode('.png', cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    np.testing.assert_array_equal(compressed_to_rgb('png', png.tobytes()), RGB)
    with pytest.raises(ImageConversionError, match='neither JPEG nor PNG'):
        compressed_to_rgb('jpeg', b'not an image')


def _jpeg(**flags) -> bytes:
    params = [cv2.IMWRITE_JPEG_PROGRESSIVE, 1] if flags.get('progressive') else []
    return cv2.imencode('.jpg', cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR), params)[1].tobytes()


@pytest.mark.parametrize('data', [_jpeg(), _jpeg(progressive=True), cv2.imencode('.png', RGB)[1].tobytes()],
                         ids=['jpeg', 'progressive', 'png'])
def test_compressed_size_is_read_from_the_header(data) -> None:
    assert compressed_size(data) == (32, 24)
    assert compressed_to_rgb('x', data).shape == (24, 32, 3)


def test_decompression_bomb_is_refused_before_decoding(monkeypatch) -> None:
    bomb = png_declaring(20000, 20000)
    assert len(bomb) < 200_000 and compressed_size(bomb) == (20000, 20000)

    def decoder_reached(*_):
        raise AssertionError('the payload was handed to the decoder')  # 1.2 GB and seconds for the bomb
    monkeypatch.setattr(cv2, 'imdecode', decoder_reached)
    with pytest.raises(ImageConversionError, match='above max_image_pixels'):
        compressed_to_rgb('png', bomb, max_pixels=4096 * 4096)
    jpeg = bytearray(_jpeg())
    sof = next(i for i in range(2, len(jpeg) - 1) if jpeg[i] == 0xFF and jpeg[i + 1] == 0xC0)
    jpeg[sof + 5:sof + 9] = struct.pack('>HH', 60000, 60000)
    with pytest.raises(ImageConversionError, match='60000x60000'):
        compressed_to_rgb('jpeg', bytes(jpeg), max_pixels=4096 * 4096)


@pytest.mark.parametrize('cut', ['empty', 'half', 'header_only', 'random', 'zeros'])
@pytest.mark.parametrize('kind', ['jpeg', 'png'])
def test_truncated_random_and_empty_payloads_are_refused(kind, cut) -> None:
    data = _jpeg() if kind == 'jpeg' else cv2.imencode('.png', RGB)[1].tobytes()
    bad = {'empty': b'', 'half': data[:len(data) // 2], 'header_only': data[:30],
           'random': bytes(np.random.default_rng(3).integers(0, 256, len(data), dtype=np.uint8)),
           'zeros': bytes(len(data))}[cut]
    with pytest.raises(ImageConversionError):
        compressed_to_rgb(kind, bad)


def test_raw_frames_above_the_pixel_limit_are_refused() -> None:
    msg = encode(RGB, 'rgb8')
    with pytest.raises(ImageConversionError, match='above max_image_pixels'):
        image_to_rgb(msg.height, msg.width, 'rgb8', msg.step, msg.data, max_pixels=32 * 23)
    allowed = image_to_rgb(msg.height, msg.width, 'rgb8', msg.step, msg.data, max_pixels=32 * 24)
    assert allowed.shape == RGB.shape


def test_cdr_reader_matches_rclpy_and_refuses_truncated_bytes() -> None:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CompressedImage
    from siamtpn_ros.tracking.cdr_image import parse_compressed, parse_image
    msg = encode(RGB, 'bgr8', 5)
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, 'cam_optical'
    raw = serialize_message(msg)
    parsed = parse_image(raw)
    header = parsed.header
    assert (header.stamp.sec, header.stamp.nanosec, header.frame_id) == (12, 345, 'cam_optical')
    assert (parsed.height, parsed.width, parsed.encoding, parsed.step) == (24, 32, 'bgr8', msg.step)
    assert bytes(parsed.data) == bytes(msg.data)
    np.testing.assert_array_equal(_convert(parsed), RGB)
    with pytest.raises(ImageConversionError, match='truncated'):
        parse_image(raw[:len(raw) // 2])
    with pytest.raises(ImageConversionError, match='not a CDR'):
        parse_image(b'\xff\xff')
    ok, png = cv2.imencode('.png', cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    compressed = parse_compressed(serialize_message(CompressedImage(format='png', data=png.tobytes())))
    assert compressed.format == 'png'
    np.testing.assert_array_equal(compressed_to_rgb(compressed.format, compressed.data), RGB)
