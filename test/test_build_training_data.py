"""build_training_data on a small git repository made here: frames, ground truth, stills, held-out blobs."""
import json
import subprocess
from pathlib import Path
from typing import Dict, List

import cv2
import numpy as np
import pytest
from PIL import Image

from siamtpn_core.cli.build_training_data import main as build
from siamtpn_core.data_building.annotations import parse_track_line, parse_yolo
from siamtpn_core.data_building.crops import cache_crop
from siamtpn_core.data_building.git_objects import BuildError
from siamtpn_core.training.datasets import Got10k, Stills
from siamtpn_core.training.pairs import PairProcessor, PairSettings

FRAMES = 6
SIZE = (240, 320)


def _frame(index: int) -> np.ndarray:
    rng = np.random.default_rng(index)
    image = rng.integers(0, 120, (*SIZE, 3), dtype=np.uint8)
    image[100:140, 60 + 10 * index:100 + 10 * index] = (40, 220, 250)
    return image


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(['git', '-C', str(repo), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def _write_image(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image)


def _make_repository(root: Path) -> Dict[str, str]:
    """owner+name/repo, a clone with one track, one held-out track and a YOLO still set."""
    repo = root / 'mirrors' / 'someone+data' / 'repo'
    repo.mkdir(parents=True)
    _git(repo, 'init', '-q')
    for i in range(FRAMES):
        _write_image(repo / 'seq' / 'walk' / f'{i + 1:04d}.jpg', _frame(i))
        _write_image(repo / 'seq' / 'held' / f'{i + 1:04d}.jpg', _frame(i + 50))
    boxes = ''.join(f'{60 + 10 * i},100,40,40\n' for i in range(FRAMES))
    (repo / 'seq' / 'walk.txt').write_text(boxes)
    (repo / 'seq' / 'held.txt').write_text(boxes)
    still = _frame(99)
    still[20:60, 20:80] = 255
    still[150:200, 200:260] = 250
    _write_image(repo / 'photos' / 'images' / 'a.jpg', still)
    (repo / 'photos' / 'labels').mkdir(parents=True)
    (repo / 'photos' / 'labels' / 'a.txt').write_text(
        f'0 {50 / 320} {40 / 240} {60 / 320} {40 / 240}\n0 {230 / 320} {175 / 240} {60 / 320} {50 / 240}\n'
        f'0 {5 / 320} {5 / 240} {4 / 320} {4 / 240}\n')
    _write_image(repo / 'photos' / 'images' / 'b.jpg', _frame(98))
    (repo / 'photos' / 'labels' / 'b.txt').write_text(f'0 0.5 0.5 {50 / 320} {60 / 240}\n')
    _git(repo, 'add', '-A')
    _git(repo, '-c', 'user.email=t@t', '-c', 'user.name=t', 'commit', '-q', '-m', 'data')
    return {'commit': _git(repo, 'rev-parse', 'HEAD'), 'repo': str(repo),
            'walk_first': _git(repo, 'rev-parse', 'HEAD:seq/walk/0001.jpg'),
            'held_first': _git(repo, 'rev-parse', 'HEAD:seq/held/0001.jpg'),
            'held_third': _git(repo, 'rev-parse', 'HEAD:seq/held/0003.jpg')}


def _track(name: str, folder: str, commit: str, first_blob: str, **changes) -> dict:
    record = {'track': name, 'dataset': 'test', 'sequence': name, 'repo': 'someone/data', 'commit': commit,
              'frames_dir': f'seq/{folder}', 'first_frame_file': '0001.jpg',
              'last_frame_file': f'{FRAMES:04d}.jpg', 'gt_repo': 'someone/data', 'gt_commit': commit,
              'gt_path': f'seq/{folder}.txt', 'gt_format': 'x,y,w,h', 'gt_first_frame_number': 1,
              'first_gt_line': 1, 'last_gt_line': FRAMES, 'frame_size': [320, 240], 'n_absent_lines': 0,
              'first_frame_blob': first_blob, 'licence': 'test', 'in_data_train': True}
    record.update(changes)
    return record


def _catalogue(root: Path, made: Dict[str, str], tracks: List[dict], heldout: List[str]) -> Path:
    folder = root / 'catalogue'
    folder.mkdir(exist_ok=True)
    (folder / 'sot.json').write_text(json.dumps(tracks))
    stills = [{'dataset': 'photos', 'repo': 'someone/data', 'commit': made['commit'],
               'images_dir': ['photos/images'], 'annotations': ['photos/labels'], 'format': 'yolo',
               'licence': 'test'}]
    (folder / 'stills.json').write_text(json.dumps(stills))
    (folder / 'heldout_blobs.txt').write_text(''.join(b + '\n' for b in heldout))
    return folder


def _run(root: Path, catalogue: Path, validation: str = '') -> int:
    return build(['--catalogue', str(catalogue), '--mirrors', str(root / 'mirrors'), '--out',
                  str(root / 'out'), '--workers', '1', '--validation', validation])


@pytest.fixture
def made(tmp_path) -> Dict[str, str]:
    return _make_repository(tmp_path)


def test_a_track_becomes_a_crop_cache_with_provenance_and_boxes_on_the_target(tmp_path, made) -> None:
    catalogue = _catalogue(tmp_path, made, [_track('walk', 'walk', made['commit'], made['walk_first'])], [])
    assert _run(tmp_path, catalogue) == 0
    folder = tmp_path / 'out' / 'tracks' / 'walk'
    assert (tmp_path / 'out' / 'tracks' / 'list.txt').read_text().split() == ['walk']
    boxes = np.loadtxt(folder / 'groundtruth.txt', delimiter=',')
    provenance = json.loads((folder / 'provenance.json').read_text())
    assert len(boxes) == FRAMES == len(provenance['frames'])
    for box, frame in zip(boxes, provenance['frames']):
        crop = cv2.imread(str(folder / frame['file']))
        x, y, w, h = np.round(box).astype(int)
        inside = crop[y + 3:y + h - 3, x + 3:x + w - 3].reshape(-1, 3).mean(axis=0)
        assert np.allclose(inside, (40, 220, 250), atol=12)          # the yellow target, not background
        assert abs(x + w / 2 - crop.shape[1] / 2) < 1.5              # centred in its crop
        assert frame['source'].startswith('seq/walk/') and len(frame['blob']) == 40
    assert provenance['commit'] == made['commit']


def test_a_held_out_frame_refuses_its_track_and_is_never_written(tmp_path, made) -> None:
    tracks = [_track('walk', 'walk', made['commit'], made['walk_first']),
              _track('held', 'held', made['commit'], made['held_first'])]
    catalogue = _catalogue(tmp_path, made, tracks, [made['held_third']])
    assert _run(tmp_path, catalogue) == 1
    report = {r['name']: r for r in json.loads((tmp_path / 'out' / 'build_report.json').read_text())}
    assert 'held out for evaluation' in report['held']['refused']
    assert not (tmp_path / 'out' / 'tracks' / 'held').exists()
    assert report['walk']['written'] == FRAMES


def test_mismatches_are_refused_with_the_reason(tmp_path, made) -> None:
    tracks = [_track('short_gt', 'walk', made['commit'], made['walk_first'], last_gt_line=FRAMES - 1),
              _track('no_mirror', 'walk', made['commit'], made['walk_first'], repo='nobody/absent'),
              _track('no_path', 'nowhere', made['commit'], made['walk_first']),
              _track('other_video', 'walk', made['commit'], made['held_first'])]
    catalogue = _catalogue(tmp_path, made, tracks, [])
    assert _run(tmp_path, catalogue) == 1
    records = json.loads((tmp_path / 'out' / 'build_report.json').read_text())
    report = {r['name']: r['refused'] for r in records}
    assert 'ground-truth lines' in report['short_gt']
    assert 'no mirror or clone' in report['no_mirror']
    assert 'failed' in report['no_path'] or 'not found' in report['no_path']
    assert 'first frame blob' in report['other_video']


def test_a_box_outside_the_image_refuses_the_track(tmp_path, made) -> None:
    repo = Path(made['repo'])
    (repo / 'seq' / 'walk.txt').write_text('60,100,40,40\n' * (FRAMES - 1) + '900,900,40,40\n')
    _git(repo, '-c', 'user.email=t@t', '-c', 'user.name=t', 'commit', '-q', '-am', 'bad box')
    commit = _git(repo, 'rev-parse', 'HEAD')
    catalogue = _catalogue(tmp_path, made, [_track('walk', 'walk', commit, made['walk_first'])], [])
    assert _run(tmp_path, catalogue) == 1
    report = json.loads((tmp_path / 'out' / 'build_report.json').read_text())
    assert 'outside' in [r for r in report if r['name'] == 'walk'][0]['refused']


def test_validation_tracks_keep_native_frames_byte_for_byte(tmp_path, made) -> None:
    catalogue = _catalogue(tmp_path, made, [_track('walk', 'walk', made['commit'], made['walk_first'])], [])
    assert _run(tmp_path, catalogue, validation='walk') == 0
    folder = tmp_path / 'out' / 'validation' / 'walk'
    assert not (tmp_path / 'out' / 'tracks' / 'walk').exists()
    first = (folder / 'img' / '000001.jpg').read_bytes()
    assert first == (Path(made['repo']) / 'seq' / 'walk' / '0001.jpg').read_bytes()
    assert np.loadtxt(folder / 'groundtruth.txt', delimiter=',')[2].tolist() == [80, 100, 40, 40]


def test_stills_become_object_crops_with_same_class_distractors_and_pairs(tmp_path, made) -> None:
    catalogue = _catalogue(tmp_path, made, [], [])
    assert _run(tmp_path, catalogue) == 0
    listing = json.loads(next((tmp_path / 'out' / 'stills').glob('*/objects.json')).read_text())
    objects = listing['objects']
    assert len(objects) == 3                                  # the 4 px box is too small to take
    first = objects[0]
    assert first['source'].endswith('photos/images/a.jpg') and len(first['distractors']) == 1
    stills = Stills(str(tmp_path / 'out' / 'stills'), negative_probability=1.0)
    rng = np.random.default_rng(0)
    pairs = [stills.sample_pair(rng) for _ in range(12)]
    assert all(p.still and p.negative for p in pairs)
    processor = PairProcessor(PairSettings(search_size=128), grid=8)
    sample = processor(pairs[0], rng)
    assert not sample['positive'].any() and not sample['inside'].any()
    positive = Stills(str(tmp_path / 'out' / 'stills')).sample_pair(rng)
    assert not positive.negative and processor(positive, rng)['positive'].any()


def test_held_out_still_images_are_refused(tmp_path, made) -> None:
    blob = _git(Path(made['repo']), 'rev-parse', 'HEAD:photos/images/b.jpg')
    catalogue = _catalogue(tmp_path, made, [], [blob])
    assert _run(tmp_path, catalogue) == 0
    report = json.loads((tmp_path / 'out' / 'build_report.json').read_text())[0]
    assert 'held out for evaluation' in report['details']['refused']
    listing = json.loads(next((tmp_path / 'out' / 'stills').glob('*/objects.json')).read_text())
    assert all(not o['source'].endswith('b.jpg') for o in listing['objects'])


def test_the_cache_never_upsamples_and_keeps_the_training_scale() -> None:
    image = np.zeros((720, 1280, 3), np.uint8)
    small = cache_crop(image, (600, 300, 20, 20))
    assert small.scale == pytest.approx(1.0) and small.patch.shape[0] == 180
    large = cache_crop(image, (400, 200, 256, 256))
    assert large.scale == pytest.approx(0.25, rel=0.01)
    assert large.to_crop((400, 200, 256, 256))[2] == pytest.approx(64, rel=0.01)


def test_annotation_parsers() -> None:
    assert parse_track_line('1,2,3,4', 'x') == (1, 2, 3, 4)
    assert parse_track_line('NaN,NaN,NaN,NaN', 'x') is None
    assert parse_track_line('10\t20\t30\t20\t30\t40\t10\t40', 'x') == (10, 20, 20, 20)
    with pytest.raises(BuildError, match='expected 4'):
        parse_track_line('1,2,3', 'gt.txt:3')
    polygon = parse_yolo('3 0.1 0.1 0.5 0.1 0.5 0.5\n', 100, 200, 'x')[0]
    assert polygon.label == '3' and polygon.box == pytest.approx((10, 20, 40, 80))


def test_the_got10k_reader_takes_the_built_tracks(tmp_path, made) -> None:
    catalogue = _catalogue(tmp_path, made, [_track('walk', 'walk', made['commit'], made['walk_first'])], [])
    assert _run(tmp_path, catalogue) == 0
    pair = Got10k(str(tmp_path / 'out' / 'tracks')).sample_pair(np.random.default_rng(1))
    assert pair is not None and pair.search_box[2] == pytest.approx(40, abs=0.5)


# --- vos.json and mot.json: one track per object or identity -------------------------------------------

VIDEO_FRAMES = 36          # a track needs 30 usable frames
VIDEO_SIZE = (120, 160)    # height, width


def _video_frame(index: int) -> np.ndarray:
    return np.random.default_rng(1000 + index).integers(0, 200, (*VIDEO_SIZE, 3), dtype=np.uint8)


def _palette_mask(index: int) -> np.ndarray:
    """Object 1 moves right; object 2 (a 20×16 px block) is missing from frames 10-12."""
    mask = np.zeros(VIDEO_SIZE, np.uint8)
    mask[20:50, 10 + 2 * index:40 + 2 * index] = 1
    if not 10 <= index <= 12:
        mask[80:96, 100:120] = 2
    return mask


def _commit_all(repo: Path) -> str:
    _git(repo, 'add', '-A')
    _git(repo, '-c', 'user.email=t@t', '-c', 'user.name=t', 'commit', '-q', '-m', 'data')
    return _git(repo, 'rev-parse', 'HEAD')


def _mot_rows() -> str:
    """MOT gt.txt: id 1 runs past the right border, id 2 is hidden (visibility 0.3) in frames 4-6, id 3 is
    too short, id 4 has too small a box, a static person (class 7, consider 0) is an ignored region."""
    rows = []
    for f in range(1, VIDEO_FRAMES + 1):
        rows.append(f'{f},1,{70 + 2 * f},10,30,40,1,1,1.0')
        rows.append(f'{f},2,20,60,24,30,1,1,{0.3 if 4 <= f <= 6 else 0.9}')
        rows.append(f'{f},4,70,70,8,20,1,1,1.0')
        rows.append(f'{f},9,5,5,10,10,0,7,1.0')
        if f <= 10:
            rows.append(f'{f},3,60,20,20,30,1,1,1.0')
    return '\n'.join(rows) + '\n'


def _kitti_rows() -> str:
    """KITTI label_02: car 0 largely occluded in frames 4-6, heavily truncated in 7; DontCare in frame 0."""
    rows = ['0 -1 DontCare -1 -1 -10 100.0 90.0 130.0 110.0 -1 -1 -1 -1000 -1000 -1000 -10']
    for f in range(VIDEO_FRAMES):
        occluded, truncated = (2 if 4 <= f <= 6 else 0), (2 if f == 7 else 0)
        rows.append(f'{f} 0 Car {truncated} {occluded} 0 {10 + f}.0 30.0 {50 + f}.0 60.0 1 1 1 0 0 0 0')
    return '\n'.join(rows) + '\n'


def _detrac_xml() -> str:
    """UA-DETRAC: target 1 covered 60 % by a region_overlap in frames 2-3 and truncated 0.6 in frame 9."""
    frames = []
    for f in range(1, VIDEO_FRAMES + 1):
        overlap = ('<occlusion><region_overlap left="40" top="20" width="24" height="20" occlusion_id="2" '
                   'occlusion_status="1"/></occlusion>' if f in (2, 3) else '')
        truncation = 0.6 if f == 9 else 0
        frames.append(f'<frame num="{f}"><target_list><target id="1"><box left="40" top="20" width="40" '
                      f'height="20"/><attribute truncation_ratio="{truncation}" vehicle_type="car"/>{overlap}'
                      '</target></target_list></frame>')
    return ('<?xml version="1.0"?><sequence name="MVI_1"><ignored_region><box left="0" top="100" '
            f'width="50" height="20"/></ignored_region>{"".join(frames)}</sequence>')


def _make_video_repository(root: Path) -> Dict[str, str]:
    """someone+videos: a binary-mask sequence, a palette one as an mp4, MOT, KITTI and DETRAC sequences."""
    repo = root / 'mirrors' / 'someone+videos' / 'repo'
    repo.mkdir(parents=True)
    _git(repo, 'init', '-q')
    writer = cv2.VideoWriter(str(repo / 'pal.mp4'), cv2.VideoWriter_fourcc(*'mp4v'), 24,
                             (VIDEO_SIZE[1], VIDEO_SIZE[0]))
    (repo / 'pal').mkdir()
    for i in range(VIDEO_FRAMES):
        frame = _video_frame(i)
        _write_image(repo / 'bin' / 'frames' / f'{i:05d}.jpg', frame)
        binary = np.zeros(VIDEO_SIZE, np.uint8)
        if i not in (5, 6):
            binary[30:70, 40 + i:80 + i] = 255
        _write_image(repo / 'bin' / 'masks' / f'{i:05d}.png', binary)
        writer.write(frame)
        palette = Image.fromarray(_palette_mask(i), mode='P')
        palette.putpalette([0, 0, 0, 128, 0, 0, 0, 128, 0] + [0] * 759)
        palette.save(repo / 'pal' / f'{i:05d}.png')
        _write_image(repo / 'mot' / 'img1' / f'{i + 1:06d}.jpg', frame)
        _write_image(repo / 'kitti' / '0001' / f'{i:06d}.png', frame)
        _write_image(repo / 'detrac' / 'MVI_1' / f'img{i + 1:05d}.jpg', frame)
    writer.release()
    (repo / 'mot' / 'gt').mkdir()
    (repo / 'mot' / 'gt' / 'gt.txt').write_text(_mot_rows())
    (repo / 'mot' / 'seqinfo.ini').write_text(f'[Sequence]\nseqLength={VIDEO_FRAMES}\n')
    (repo / 'kitti' / '0001.txt').write_text(_kitti_rows())
    (repo / 'detrac' / 'MVI_1.xml').write_text(_detrac_xml())
    return {'commit': _commit_all(repo), 'repo': str(repo)}


def _vos(sequence: str, at: str, **changes) -> dict:
    palette = sequence == 'pal'
    record = {'repo': 'someone/videos', 'commit': at, 'sequence': sequence,
              'paths': {'frames_video': 'pal.mp4', 'annotations_dir': 'pal'} if palette else
              {'frames_dir': 'bin/frames', 'annotations_dir': 'bin/masks'},
              'format': 'mask PNG palette ids' if palette else 'mask PNG, DAVIS-2016 binary (0/255)',
              'first_frame_file': 'pal.mp4 (frame 0)' if palette else 'bin/frames/00000.jpg',
              'n_frames': VIDEO_FRAMES, 'n_annotation_files': VIDEO_FRAMES,
              'objects': [{'id': 1}, {'id': 2}] if palette else [{'id': 1}], 'licence': 'test'}
    record.update(changes)
    return record


def _mot(kind: str, at: str, **changes) -> dict:
    records = {
        'mot': {'sequence': 'MOT17-09-DPM', 'format': 'MOT gt.txt columns', 'first_frame_number': 1,
                'paths': {'frames_dir': 'mot/img1', 'annotation': 'mot/gt/gt.txt',
                          'seqinfo': 'mot/seqinfo.ini'},
                'n_annotation_lines': 4 * VIDEO_FRAMES + 10},
        'kitti': {'sequence': '0001', 'format': 'KITTI tracking label_02', 'first_frame_number': 0,
                  'paths': {'frames_dir': 'kitti/0001', 'annotation': 'kitti/0001.txt'},
                  'n_annotation_lines': VIDEO_FRAMES + 1},
        'detrac': {'sequence': 'MVI_1', 'format': 'UA-DETRAC XML', 'first_frame_number': 1,
                   'paths': {'frames_dir': 'detrac/MVI_1', 'annotation': 'detrac/MVI_1.xml'},
                   'n_boxes': VIDEO_FRAMES}}
    record = {'repo': 'someone/videos', 'commit': at, 'frame_size': [VIDEO_SIZE[1], VIDEO_SIZE[0]],
              'n_frames': VIDEO_FRAMES, 'licence': 'test', **records[kind]}
    record.update(changes)
    return record


def _video_catalogue(root: Path, vos: List[dict], mot: List[dict], heldout: List[str] = ()) -> Path:
    folder = root / 'catalogue'
    folder.mkdir(exist_ok=True)
    for name, records in (('sot.json', []), ('stills.json', []), ('vos.json', vos), ('mot.json', mot)):
        (folder / name).write_text(json.dumps(records))
    (folder / 'heldout_blobs.txt').write_text(''.join(b + '\n' for b in heldout))
    return folder


def _run_videos(root: Path, catalogue: Path, *options: str) -> int:
    return build(['--catalogue', str(catalogue), '--mirrors', str(root / 'mirrors'), '--out',
                  str(root / 'out'), '--workers', '1', '--validation', '', '--validation-video', '',
                  *options])


def _report(root: Path) -> Dict[str, dict]:
    return {r['name']: r for r in json.loads((root / 'out' / 'build_report.json').read_text())}


def _frame_boxes(folder: Path) -> List[object]:
    """Each frame's box mapped back to frame pixels from the crop (None where absent)."""
    lines = (folder / 'groundtruth.txt').read_text().split()
    absent = (folder / 'absence.label').read_text().split()
    frames = json.loads((folder / 'provenance.json').read_text())['frames']
    assert len(lines) == len(absent) == len(frames)
    boxes = []
    for line, flag, frame in zip(lines, absent, frames):
        x, y, w, h = (float(v) for v in line.split(','))
        s = frame['scale']
        boxes.append(None if flag == '1' else
                     tuple(round(v, 1) for v in (frame['x0'] + x / s, frame['y0'] + y / s, w / s, h / s)))
    return boxes


@pytest.fixture
def videos(tmp_path) -> Dict[str, str]:
    return _make_video_repository(tmp_path)


def test_masks_become_boxes_binary_palette_and_absent_frames(tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [_vos('bin', videos['commit']), _vos('pal', videos['commit'])], [])
    assert _run_videos(tmp_path, catalogue) == 0
    tracks = tmp_path / 'out' / 'tracks'
    assert (tracks / 'list.txt').read_text().split() == ['davis_bin_1', 'davis_pal_1', 'davis_pal_2']
    binary = _frame_boxes(tracks / 'davis_bin_1')
    assert binary[0] == (40, 30, 40, 40) and binary[9] == (49, 30, 40, 40)
    assert binary[5] is None and binary[6] is None and len(binary) == VIDEO_FRAMES
    first = _frame_boxes(tracks / 'davis_pal_1')
    assert first[3] == (16, 20, 30, 30) and all(b is not None for b in first)
    second = _frame_boxes(tracks / 'davis_pal_2')
    assert second[9] == (100, 80, 20, 16) and second[10:13] == [None] * 3
    provenance = json.loads((tracks / 'davis_pal_2' / 'provenance.json').read_text())
    assert provenance['object_id'] == 2 and provenance['commit'] == videos['commit']
    assert provenance['frames'][4]['video_frame'] == 4 and provenance['frames'][4]['source'] == 'pal.mp4#4'
    assert len(provenance['frames'][4]['annotation_blob']) == 40


def test_a_mask_the_catalogue_marks_unusable_is_refused(tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [_vos('bin', videos['commit'], track_usable_as_is=False,
                                                 quality='LOW: shadow included')], [])
    assert _run_videos(tmp_path, catalogue) == 1
    assert 'unusable as boxes' in _report(tmp_path)['davis_bin']['refused']
    assert not (tmp_path / 'out' / 'tracks' / 'davis_bin_1').exists()


def test_mot_rows_become_identity_tracks_clipped_hidden_absent_ignored_kept(tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [], [_mot('mot', videos['commit'])])
    assert _run_videos(tmp_path, catalogue, '--only', 'mot') == 0
    tracks = tmp_path / 'out' / 'tracks'
    assert (tracks / 'list.txt').read_text().split() == ['mot17_09_id1', 'mot17_09_id2']
    report = _report(tmp_path)
    assert report['mot17_09_id3']['kind'] == 'skipped' and report['mot17_09_id4']['kind'] == 'skipped'
    one = _frame_boxes(tracks / 'mot17_09_id1')
    assert one[13] == (98, 10, 30, 40)                         # inside the image: as written
    assert one[33] == (138, 10, 22, 40) and len(one) == VIDEO_FRAMES   # 138 + 30 past 160: clipped
    two = _frame_boxes(tracks / 'mot17_09_id2')
    assert [i for i, b in enumerate(two) if b is None] == [3, 4, 5]    # frames 4-6, visibility 0.3
    provenance = json.loads((tracks / 'mot17_09_id2' / 'provenance.json').read_text())
    assert provenance['frames'][0]['ignored'] == [[5, 5, 10, 10]]
    assert provenance['identity'] == 2 and 'visibility < 0.5' in provenance['rule']


def test_kitti_occlusion_and_truncation_make_absent_frames_and_dontcare_is_kept(tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [], [_mot('kitti', videos['commit'])])
    assert _run_videos(tmp_path, catalogue) == 0
    folder = tmp_path / 'out' / 'tracks' / 'kitti0001_id0'
    boxes = _frame_boxes(folder)
    assert [i for i, b in enumerate(boxes) if b is None] == [4, 5, 6, 7]
    assert boxes[2] == (12, 30, 40, 30)
    frames = json.loads((folder / 'provenance.json').read_text())['frames']
    assert frames[0]['ignored'] == [[100, 90, 30, 20]] and 'ignored' not in frames[1]


def test_detrac_overlap_and_truncation_make_absent_frames_and_ignored_regions_everywhere(
        tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [], [_mot('detrac', videos['commit'])])
    assert _run_videos(tmp_path, catalogue) == 0
    folder = tmp_path / 'out' / 'tracks' / 'detrac1_id1'
    boxes = _frame_boxes(folder)
    assert [i for i, b in enumerate(boxes) if b is None] == [1, 2, 8]
    assert boxes[0] == (40, 20, 40, 20)
    frames = json.loads((folder / 'provenance.json').read_text())['frames']
    assert all(f['ignored'] == [[0, 100, 50, 20]] for f in frames)


def test_video_refusals_say_why(tmp_path, videos) -> None:
    commit = videos['commit']
    blob = _git(Path(videos['repo']), 'rev-parse', 'HEAD:bin/frames/00007.jpg')
    vos = [_vos('bin', commit, repo='nobody/absent'), {**_vos('bin', '1' * 40), 'sequence': 'old'},
           {**_vos('bin', commit, n_frames=VIDEO_FRAMES + 1), 'sequence': 'long'},
           {**_vos('bin', commit), 'sequence': 'held'}]
    mot = [_mot('mot', commit, n_annotation_lines=5), _mot('kitti', commit, n_frames=VIDEO_FRAMES - 1)]
    catalogue = _video_catalogue(tmp_path, vos, mot, heldout=[blob])
    assert _run_videos(tmp_path, catalogue) == 1
    report = _report(tmp_path)
    assert 'no mirror or clone' in report['davis_bin']['refused']
    assert 'is not in the mirror' in report['davis_old']['refused']
    assert f'the catalogue says {VIDEO_FRAMES + 1} frames' in report['davis_long']['refused']
    assert 'held out for evaluation' in report['davis_held']['refused']
    assert 'annotation rows, the catalogue says 5' in report['mot17_09']['refused']
    assert f'the catalogue says {VIDEO_FRAMES - 1} ' in report['kitti0001']['refused']
    assert not (tmp_path / 'out' / 'tracks' / 'list.txt').exists()


def test_a_box_wholly_outside_the_image_refuses_the_sequence(tmp_path, videos) -> None:
    repo = Path(videos['repo'])
    with open(repo / 'kitti' / '0001.txt', 'a') as handle:
        handle.write('3 5 Car 0 0 0 500.0 300.0 540.0 330.0 1 1 1 0 0 0 0\n')
    commit = _commit_all(repo)
    catalogue = _video_catalogue(tmp_path, [], [_mot('kitti', commit, n_annotation_lines=VIDEO_FRAMES + 2)])
    assert _run_videos(tmp_path, catalogue) == 1
    assert 'lies outside the 160×120 image' in _report(tmp_path)['kitti0001']['refused']


def test_a_validation_identity_is_written_native_and_its_scene_is_never_trained_on(tmp_path, videos) -> None:
    catalogue = _video_catalogue(tmp_path, [_vos('bin', videos['commit'])], [_mot('mot', videos['commit'])])
    assert _run_videos(tmp_path, catalogue, '--only', 'vos') == 0
    assert _run_videos(tmp_path, catalogue, '--only', 'mot', '--validation-video', 'mot17_09_id2') == 0
    out = tmp_path / 'out'
    assert (out / 'tracks' / 'list.txt').read_text().split() == ['davis_bin_1']    # the vos build kept
    assert not (out / 'tracks' / 'mot17_09_id1').exists() and not (out / 'tracks' / 'mot17_09_id2').exists()
    report = _report(tmp_path)
    assert report['mot17_09_id1']['kind'] == 'excluded' and report['davis_bin_1']['kind'] == 'track'
    folder = out / 'validation' / 'mot17_09_id2'
    assert (folder / 'img' / '000001.jpg').read_bytes() == (Path(videos['repo']) / 'mot' / 'img1' /
                                                            '000001.jpg').read_bytes()
    lines = (folder / 'groundtruth.txt').read_text().split()
    assert len(lines) == VIDEO_FRAMES == len(list((folder / 'img').iterdir()))
    assert lines[0] == '20.00,60.00,24.00,30.00' and lines[3:6] == ['0,0,0,0'] * 3
    with pytest.raises(SystemExit):
        build(['--catalogue', str(catalogue), '--mirrors', str(tmp_path / 'mirrors'), '--out', str(out),
               '--only', 'nothing'])
    assert _run_videos(tmp_path, catalogue, '--validation-video', 'mot17_01_id1') == 2
