"""Declaration and validation of tracker_node's parameters."""
import math
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from siamtpn_core.checkpoint import SHIPPED_MODELS
from siamtpn_core.robust import RobustConfig

ROBUST = RobustConfig()

# name -> (default, description)
DEFAULTS: Dict[str, Tuple[Any, str]] = {
    'weights': ('', 'checkpoint: official .pth.tar, bare state_dict or siamtpn_ros format; '
                    'empty: the shipped model `model` names'),
    'model': ('default', 'the shipped model loaded when weights is empty: default (the accurate one) or '
                         'fast'),
    'backend': ('auto', 'inference backend: auto (the fastest that runs here), torch, onnxruntime, openvino, '
                        'amx or avx2'),
    'precision': ('auto', "inference precision: auto (the backend's fastest on this kind of CPU), fp32, "
                          'bf16 (openvino, amx) or int8 (openvino, onnxruntime)'),
    'threads': (1, 'CPU threads for inference'),
    'search_size': (0, "search crop side in pixels; 0: the checkpoint's own (320 for official models)"),
    'template_size': (0, "template crop side in pixels; 0: the checkpoint's own (80)"),
    'search_factor': (0.0, "search crop side / sqrt(box area); 0: the checkpoint's own (5.0 for official "
                           'models)'),
    'template_factor': (0.0, "template crop side / sqrt(box area); 0: the checkpoint's own (1.5)"),
    'hanning_factor': (0.01, 'official mode: weight of the cosine window on the score map (robust mode: '
                             'robust_window_influence)'),
    'score_threshold': (0.3, 'confidence below which a frame is weak (no detection published)'),
    'lost_after_frames': (5, 'weak frames in a row before the state turns LOST'),
    'crop': ('official', 'official (exact crop) or warp (one affine warp, faster, within a grey level)'),
    'tracker_mode': ('robust', "robust (trusted state, re-detection, look-alike handling, ego-motion) or "
                               "official (exactly the paper's tracker)"),
    'robust_motion': (True, 'robust mode: search around a constant-velocity prediction, gate peaks by it'),
    'robust_distractors': (True, 'robust mode: choose peaks by appearance too, remember look-alikes'),
    'robust_redetect': (True, 'robust mode: while LOST, sweep the frame with the stored template'),
    'robust_window_influence': (ROBUST.window_influence, 'robust mode: weight of the cosine window on the '
                                                         'score map'),
    'robust_size_penalty': (ROBUST.size_penalty, 'robust mode: penalty on a change of box size or aspect '
                                                 "ratio between frames (SiamRPN's penalty_k); 0: none"),
    'robust_own_slack': (-1.0, 'robust mode: a searched box must look as much like the target as it has '
                               'looked like itself, less this slack (0.1 keeps look-alikes out); negative: '
                               'off'),
    'robust_tint_slack': (ROBUST.tint_slack, "robust mode: a box's mean chroma must be as close to the "
                                             "target's as the target has stayed to itself, less this slack "
                                             '(keeps recoloured look-alikes out); negative: off'),
    'robust_target_model': (False, 'robust mode: learn online what tells the target from the other peaks '
                                   'seen beside it, and refuse a box placed nearer those'),
    'ego_motion': (True, 'robust mode: move the search by the head motion seen on joint_states (with '
                         'camera_info for the focal length)'),
    'pan_joint': ('pan_joint', 'name of the pan joint in joint_states (radians, positive turns left)'),
    'tilt_joint': ('tilt_joint', 'name of the tilt joint in joint_states (radians, positive turns down)'),
    'max_frame_age_ms': (500.0, 'frames older than this (now - stamp) are dropped; 0 disables'),
    'max_image_pixels': (4096 * 4096, 'frames of more pixels are refused (compressed ones before decoding); '
                                      '0: no limit'),
    'resolution_change_frames': (5, 'frames in a row of a new resolution (other aspect ratio) before the '
                                    'track stops; fewer are ignored as strays'),
    'compressed': (False, 'subscribe to image/compressed instead of image'),
    'image_reliability': ('best_effort', 'image QoS reliability: best_effort or reliable'),
    'publish_debug_image': (False, 'publish ~/debug_image with the box drawn'),
    'class_id': ('target', 'class_id of the published hypothesis'),
}
# 0 takes the checkpoint's own value (its record's crops, else the official tracker's).
CHECKPOINT_CROPS = ('search_size', 'template_size', 'search_factor', 'template_factor')
# Changing these needs a new network or subscription: refused at run time.
RESTART_ONLY = ('weights', 'model', 'backend', 'precision', 'threads', 'search_size', 'template_size', 'crop',
                'search_factor', 'template_factor', 'hanning_factor', 'compressed', 'image_reliability',
                'tracker_mode', 'robust_motion', 'robust_distractors', 'robust_redetect', 'ego_motion',
                'robust_window_influence', 'robust_size_penalty', 'robust_own_slack', 'robust_target_model',
                'robust_tint_slack', 'pan_joint', 'tilt_joint')

_CHECKS: Dict[str, Tuple[Callable[[Any], bool], str]] = {
    'threads': (lambda v: v >= 1, 'must be >= 1'),
    'search_size': (lambda v: v == 0 or (v >= 64 and v % 16 == 0), 'must be 0 or a multiple of 16, >= 64'),
    'template_size': (lambda v: v == 0 or (v >= 32 and v % 16 == 0), 'must be 0 or a multiple of 16, >= 32'),
    'search_factor': (lambda v: v >= 0, "must be > 0 (0: the checkpoint's own)"),
    'template_factor': (lambda v: v >= 0, "must be > 0 (0: the checkpoint's own)"),
    'hanning_factor': (lambda v: 0 <= v <= 1, 'must be in [0, 1]'),
    'robust_window_influence': (lambda v: 0 <= v <= 1, 'must be in [0, 1]'),
    'robust_size_penalty': (lambda v: 0 <= v <= 10, 'must be in [0, 10]'),
    'robust_own_slack': (lambda v: v <= 1, 'must be <= 1 (negative: off)'),
    'robust_tint_slack': (lambda v: v <= 1, 'must be <= 1 (negative: off)'),
    'score_threshold': (lambda v: 0 <= v <= 1, 'must be in [0, 1]'),
    'lost_after_frames': (lambda v: v >= 1, 'must be >= 1'),
    'max_frame_age_ms': (lambda v: v >= 0, 'must be >= 0'),
    'max_image_pixels': (lambda v: v >= 0, 'must be >= 0'),
    'resolution_change_frames': (lambda v: v >= 1, 'must be >= 1'),
    'image_reliability': (lambda v: v in ('best_effort', 'reliable'), "must be 'best_effort' or 'reliable'"),
    'crop': (lambda v: v in ('official', 'warp'), "must be 'official' or 'warp'"),
    'model': (lambda v: v in SHIPPED_MODELS, f"must be one of {', '.join(SHIPPED_MODELS)}"),
    'tracker_mode': (lambda v: v in ('official', 'robust'), "must be 'official' or 'robust'"),
}


def declare(node) -> None:
    """Declare every parameter with its description, plus the dynamically typed `target_box`."""
    for name, (default, description) in DEFAULTS.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=description))
    node.declare_parameter('target_box', None, ParameterDescriptor(
        description='[x, y, w, h] in pixels sets the target on the latest frame; [] stops tracking',
        dynamic_typing=True))


def check_backend(backend: str, precision: str) -> Optional[str]:
    """Reason why the backend / precision pair cannot run, or None."""
    from siamtpn_core.backends import PRECISIONS
    if backend not in PRECISIONS:
        return f"backend={backend!r} refused: use one of {', '.join(sorted(PRECISIONS))}"
    if precision not in PRECISIONS[backend]:
        return f"precision={precision!r} refused: backend {backend} runs {' or '.join(PRECISIONS[backend])}"
    return None


def check_value(name: str, value: Any) -> Optional[str]:
    """Reason why `value` is not acceptable for `name`, or None when it is."""
    check = _CHECKS.get(name)
    if check and not check[0](value):
        return f'{name}={value!r} refused: {check[1]}'
    return None


def parse_target_box(parameter: Parameter) -> Tuple[Optional[List[float]], Optional[str]]:
    """Return (box or [] to stop, None) or (None, reason) for a `target_box` value."""
    kind = parameter.type_
    if kind == Parameter.Type.NOT_SET:
        return [], None
    array_types = (Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY)
    value = parameter.value
    if kind in (Parameter.Type.BOOL_ARRAY, Parameter.Type.STRING_ARRAY, Parameter.Type.BYTE_ARRAY) \
            and len(value) == 0:
        return [], None
    if kind not in array_types:
        return None, f'target_box must be an array of 4 numbers [x, y, w, h], got {kind.name.lower()}'
    box = [float(v) for v in value]
    if not box:
        return [], None
    if len(box) != 4:
        return None, f'target_box must have 4 values [x, y, w, h], got {len(box)}'
    return box, None


# siamtpn_core's TrackerConfig.min_side, for callers that do not load the tracker (test_tracker_node checks).
DEFAULT_MIN_SIDE = 10.0


def check_box_in_frame(box: Sequence[float], width: int, height: int, min_side: float) -> Optional[str]:
    """Reason why `box` cannot be a target in a width x height frame, or None.

    Sides below `min_side` (the tracker's smallest box) are refused: such a box is a mistake, e.g. a
    Python int put into a float64 field without ROS_PYTHON_CHECK_FIELDS arrives as 5e-324.
    """
    if not all(math.isfinite(v) for v in box):
        return f'target_box {list(box)} is not finite'
    x, y, w, h = box
    if w <= 0 or h <= 0:
        return f'target_box {list(box)}: width and height must be positive'
    if w < min_side or h < min_side:
        return (f'target_box {list(box)}: width and height must be at least {min_side:g} px '
                "(the tracker's minimum)")
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        return f'target_box {list(box)} lies outside the {width}x{height} image'
    return None
