"""Scripted scenes and geometry helpers shared by the robust-mode tests."""
import numpy as np

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import CameraView, RobustConfig, RobustTracker
from siamtpn_core.synthetic import paste_sprite, random_sprite, random_texture
from siamtpn_ros.ptz.ptz_scene import CameraModel


def centre(box) -> tuple:
    """Return the centre of an x, y, w, h box."""
    return box[0] + box[2] / 2, box[1] + box[3] / 2


def view(pan: float = 0.0, tilt: float = 0.0, zoom: float = 1.0, camera: CameraModel = CameraModel()):
    """Return the simulator camera's view at a head pose."""
    return CameraView(pan, tilt, *camera.intrinsics(zoom))


def scene(count: int, target_at, look_alike_at=None, seed: int = 4, size=(360, 640), recolour: float = 0.35):
    """Frames of a sprite over a texture; `target_at(i)` gives its centre (None: out of sight).

    The look-alike is the sprite with each colour channel shifted by up to `recolour` of full scale.
    """
    rng = np.random.default_rng(seed)
    background = random_texture(rng, *size, shapes=60, shape_scale=60)
    sprite = random_sprite(rng)
    look_alike = sprite.recoloured(rng, recolour)
    frames, boxes = [], []
    for i in range(count):
        frame = background.copy()
        if look_alike_at is not None:
            paste_sprite(frame, look_alike, look_alike_at(i), 56)
        where = target_at(i)
        boxes.append(None if where is None else paste_sprite(frame, sprite, where, 56))
        frames.append(frame)
    return frames, boxes


def look_alike_after_the_target(count: int = 60, followed: int = 34, recolour: float = 0.25, seed: int = 4):
    """Return frames, target boxes and look-alike boxes (None while out of sight) of a look-alike after.

    The target, followed for `followed` frames (2 s: enough for its own-likeness record), vanishes; a
    look-alike of fairly close colours (each channel shifted by up to `recolour`), never seen beside
    it, comes in from the right.
    """
    def look_alike_at(i):
        return None if i < followed else (500 - 12 * (i - followed), 180)
    frames, boxes = scene(count, lambda i: (280 + 2 * i, 180) if i < followed else None,
                          lambda i: look_alike_at(i) or (-200, -200), seed=seed, recolour=recolour)
    _, look_alike = scene(count, look_alike_at, seed=seed, recolour=recolour)
    return frames, boxes, look_alike


def look_alike_beside_then_in_place(recolour: float, seed: int = 4, count: int = 30):
    """Return frames, target boxes and look-alike boxes of a look-alike beside the target, then in its place.

    The look-alike stands 1.6 sides from the target, then moves onto the spot where the target vanished
    after 12 frames. At `recolour` 0.1 its colour likeness is 0.92-0.95 (seeds 4 and 5): too close to be
    remembered as a rival.
    """
    def look_alike_at(i):
        return (390, 180) if i < 12 else (max(390 - 10 * (i - 11), 330), 180)
    frames, boxes = scene(count, lambda i: (300 + 2 * i, 180) if i < 12 else None, look_alike_at, seed=seed,
                          recolour=recolour)
    _, look_alike = scene(count, look_alike_at, seed=seed, recolour=recolour)
    return frames, boxes, look_alike


def core_states(settings: RobustConfig, frames, box) -> list:
    """Run the default model's robust tracker with `settings` over `frames` from `box`; each later state."""
    core = RobustTracker.from_checkpoint(str(DEFAULT_MODEL), robust=settings)
    core.init(frames[0], box)
    return [core.track(frame).state.value for frame in frames[1:]]
