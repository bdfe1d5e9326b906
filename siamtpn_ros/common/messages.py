"""Builders of the messages tracker_node publishes, and reading a header's stamp."""
from typing import Dict, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header
from vision_msgs.msg import Detection2D, ObjectHypothesisWithPose


def seconds_of(header: Header) -> float:
    """Return a header's stamp in seconds."""
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def detection(header: Header, box_xywh: Sequence[float], score: float, class_id: str,
              target_id: str) -> Detection2D:
    """Build a Detection2D in pixels with the image's header."""
    x, y, w, h = box_xywh
    msg = Detection2D(header=header, id=target_id)
    msg.bbox.center.position.x = x + w / 2.0
    msg.bbox.center.position.y = y + h / 2.0
    msg.bbox.size_x, msg.bbox.size_y = float(w), float(h)
    hypothesis = ObjectHypothesisWithPose()
    hypothesis.hypothesis.class_id = class_id
    hypothesis.hypothesis.score = float(score)
    msg.results.append(hypothesis)
    return msg


def box_from_detection(msg: Detection2D) -> list:
    """[x, y, w, h] of a Detection2D's bbox."""
    w, h = msg.bbox.size_x, msg.bbox.size_y
    return [msg.bbox.center.position.x - w / 2.0, msg.bbox.center.position.y - h / 2.0, w, h]


def timing(header: Header, node_name: str, values: Dict[str, object]) -> DiagnosticArray:
    """Build a DiagnosticArray with one status whose key/values carry the per-frame timing."""
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name=f'{node_name}: timing',
                              message=str(values.get('state', '')), hardware_id='siamtpn')
    status.values = [KeyValue(key=k, value=f'{v:.3f}' if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    return DiagnosticArray(header=header, status=[status])


def timing_values(msg: DiagnosticArray) -> Dict[str, str]:
    """Return the key/values of a timing message (as `timing` builds it) as a dict."""
    return {kv.key: kv.value for kv in msg.status[0].values}
