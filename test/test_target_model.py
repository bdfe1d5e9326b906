"""The online target model: a discriminant between the target's looks and the other peaks seen."""
from siamtpn_core.robust.candidates import appearance, similarity
from siamtpn_core.robust.target_model import descriptor, TargetModel
from robust_scenes import scene


def frames_with_a_look_alike(count: int, recolour: float, seed: int = 4):
    """(frame, target box, look-alike box) of a sprite and its slightly recoloured look-alike, both moving."""
    def look_alike_at(i):
        return 420 - 3 * i, 170 + i
    frames, targets = scene(count, lambda i: (200 + 4 * i, 180 - i), look_alike_at, seed=seed,
                            recolour=recolour)
    _, others = scene(count, look_alike_at, seed=seed, recolour=recolour)
    return list(zip(frames, targets, others))


def test_a_model_without_other_peaks_has_nothing_to_say() -> None:
    frame, target, other = frames_with_a_look_alike(1, 0.1)[0]
    model = TargetModel()
    assert not model.active and model.likeness(descriptor(frame, other)) == 1.0
    model.add(descriptor(frame, target))
    assert not model.active and model.likeness(descriptor(frame, other)) == 1.0


def test_it_tells_a_look_alike_of_close_colours_from_the_target_on_later_frames() -> None:
    frames = frames_with_a_look_alike(20, 0.1)
    first, target, other = frames[0]
    assert similarity(appearance(first, target), appearance(first, other)) > 0.9  # colours alone: alike
    model = TargetModel()
    for frame, target, other in frames[:10]:
        model.add(descriptor(frame, target), [descriptor(frame, other)])
    assert model.active
    for frame, target, other in frames[10:]:   # frames it did not learn from
        assert model.likeness(descriptor(frame, target)) > 0.7
        assert model.likeness(descriptor(frame, other)) < 0.3


def test_a_box_too_small_or_outside_the_image_has_no_descriptor() -> None:
    frame, target, other = frames_with_a_look_alike(1, 0.1)[0]
    assert descriptor(frame, (10, 10, 2, 2)) is None
    assert descriptor(frame, (700, 400, 40, 40)) is None
    assert descriptor(frame, target).shape == (30,)
    model = TargetModel()
    model.add(descriptor(frame, target), [descriptor(frame, other)])
    assert model.likeness(None) == 0.0


def test_reset_forgets_both_sides() -> None:
    frame, target, other = frames_with_a_look_alike(1, 0.1)[0]
    model = TargetModel()
    model.add(descriptor(frame, target), [descriptor(frame, other)])
    model.reset()
    assert not model.active
