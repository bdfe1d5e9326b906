"""Setting tracker_node's target as an operator at the camera does: the true box, once the target is in view.

A person looks at the screen, waits until the target is there, draws its box and watches whether the
tracker follows; if it refuses or shows nothing, they draw again. The demo does the same with the
simulator's ground truth, bounded in time, and says why when it gives up.
"""
import time
from typing import Callable, Optional, Tuple

from vision_msgs.msg import Detection2D

from ..bags.bag_io import detection_box
from ..common.client_node import ClientNode

Box = Tuple[float, float, float, float]
Size = Tuple[int, int]  # width, height
EDGE_PX = 2.0  # a box this close to the frame's border is cut by it


class PickError(RuntimeError):
    """The target could not be set; the message is one sentence saying why."""


def visible_box(msg: Optional[Detection2D], frame_size: Optional[Size] = None) -> Optional[Box]:
    """x, y, w, h of a ground-truth message whose target is in view (it carries a result), else None.

    ptz_sim_node sends no result while less than half of the target is in view, and a zero size when
    none of it is. With `frame_size`, a box cut by the frame's border is not in view either: a person
    waits until the whole target is on the screen before drawing it (half a target is a poor template).
    """
    if msg is None or not msg.results:
        return None
    box = detection_box(msg)
    if frame_size is not None and not _inside(box, frame_size):
        return None
    return box


def _inside(box: Box, frame_size: Size) -> bool:
    x, y, w, h = box
    return x >= EDGE_PX and y >= EDGE_PX and x + w <= frame_size[0] - EDGE_PX and \
        y + h <= frame_size[1] - EDGE_PX


def wait_for_target(client: ClientNode, latest: Callable[[], Optional[Detection2D]], timeout_s: float,
                    report: Callable[[str], None], every_s: float = 5.0,
                    frame_size: Optional[Size] = None) -> Optional[Box]:
    """Spin until the latest ground truth shows the target in view; its box, or None after `timeout_s`.

    While waiting, `report` gets a progress line every `every_s` seconds. `frame_size`: see visible_box.
    """
    start = time.monotonic()
    while True:
        box = visible_box(latest(), frame_size)
        waited = time.monotonic() - start
        if box is not None or waited >= timeout_s:
            return box
        report(f'waiting for the target to come into view ({waited:.0f} s of at most {timeout_s:.0f} s)')
        client.spin_until(lambda: visible_box(latest(), frame_size) is not None,
                          min(every_s, timeout_s - waited))


def pick_target(client: ClientNode, latest: Callable[[], Optional[Detection2D]],
                detections: Callable[[], int], report: Callable[[str], None], view_timeout_s: float = 60.0,
                picks: int = 4, detection_timeout_s: float = 10.0, node: str = 'tracker_node',
                frame_size: Optional[Size] = None) -> Box:
    """Set `node`'s target to the true box once in view, again until a detection comes; the box taken.

    Raises PickError when the target does not come into view within `view_timeout_s` (for each pick)
    or `picks` picks bring no detection. `frame_size`: wait until no border cuts it (visible_box).
    """
    for attempt in range(1, picks + 1):
        box = wait_for_target(client, latest, view_timeout_s, report, frame_size=frame_size)
        if box is None:
            raise PickError(f'the target did not come into view of the camera within {view_timeout_s:.0f} s, '
                            'so there was nothing to pick')
        rounded = [float(round(v)) for v in box]
        report(f'operator: ros2 param set /{node} target_box "{[int(v) for v in rounded]}"')
        seen = detections()
        result = client.set_parameters(node, {'target_box': rounded}, timeout=60)
        if result is None:
            raise PickError(f'/{node}/set_parameters did not answer within 60 s')
        if not result.successful:
            report(f'{node} refused the target ({result.reason}); pick {attempt} of {picks}')
            client.spin_for(1.0)
            continue
        if client.spin_until(lambda: detections() > seen, detection_timeout_s):
            return tuple(rounded)
        report(f'no detection within {detection_timeout_s:.0f} s of pick {attempt} of {picks}: picking again')
    raise PickError(f'{node} followed none of {picks} picks of the target (see its log)')
