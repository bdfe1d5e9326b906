"""Run the tracker on a folder of frames from an initial box; write OTB-format x,y,w,h lines."""
import argparse
import pathlib
import sys
import time
from typing import List, Optional

from tqdm import tqdm

from ..backends import available_backends
from ..errors import SiamTPNError
from ..sequences import list_frames, read_groundtruth, read_rgb, write_results
from ..tracker import Tracker


def parse_args(argv: Optional[List[str]]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='track_sequence', description=__doc__)
    parser.add_argument('frames', type=pathlib.Path, help='folder of frames (or a sequence with img/)')
    parser.add_argument('--weights', required=True,
                        help='official .pth.tar, state_dict or project checkpoint')
    box = parser.add_mutually_exclusive_group(required=True)
    box.add_argument('--box', type=float, nargs=4, metavar=('X', 'Y', 'W', 'H'), help='initial box')
    box.add_argument('--groundtruth', type=pathlib.Path, help='take the initial box from its first line')
    parser.add_argument('--output', type=pathlib.Path, required=True, help='results file to write')
    parser.add_argument('--backend', default='torch', choices=available_backends())
    parser.add_argument('--threads', type=int, default=1)
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of `track_sequence`."""
    args = parse_args(argv)
    try:
        frames = list_frames(args.frames)
        init_box = args.box or read_groundtruth(args.groundtruth)[0]
        if init_box is None:
            raise SiamTPNError(f'{args.groundtruth}: target absent in the first frame')
        tracker = Tracker.from_checkpoint(args.weights, backend=args.backend, threads=args.threads)
        tracker.init(read_rgb(frames[0]), init_box)
        boxes, elapsed = [tuple(init_box)], 0.0
        for path in tqdm(frames[1:], desc='tracking', unit='frame'):
            image = read_rgb(path)
            start = time.perf_counter()
            boxes.append(tracker.track(image).box_xywh)
            elapsed += time.perf_counter() - start
    except ValueError as exc:
        print(f'track_sequence: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('track_sequence: interrupted', file=sys.stderr)
        return 130
    write_results(args.output, boxes)
    fps = (len(frames) - 1) / elapsed if elapsed else float('nan')
    print(f'{len(boxes)} boxes written to {args.output}; track() {fps:.1f} FPS')
    return 0


if __name__ == '__main__':
    sys.exit(main())
