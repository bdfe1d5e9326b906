"""Per-frame `Tracker.track()` (crop, network, decode) for every backend and precision, against fp32 torch.

Teacher forcing: every frame is searched from the previous frame's ground-truth box, so all backends see
the same crops and their boxes can be compared frame by frame with the torch fp32 reference (whose
network is the official one). Prints FPS, the speed-up over the reference, and the agreement: mean IoU of
the boxes and the share of frames at IoU >= 0.95 (meaningful with trained weights), and the largest
score-map error (what random weights can show).

    .venv/bin/python scripts/benchmark_backends.py [--weights CKPT] [--sizes 320 256] [--threads 1 2]
"""
import argparse
import pathlib
import sys
import time
from typing import List, Tuple

import numpy as np
import torch

from siamtpn_core import Tracker
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.evaluation.metrics import iou
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_core.tracker import class_scores

SEQUENCES = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'sequences'
CONFIGS = [('torch', 'fp32', 'official'), ('onnxruntime', 'fp32', 'official'),
           ('openvino', 'fp32', 'official'), ('openvino', 'bf16', 'official'),
           ('openvino', 'fp32', 'warp'), ('openvino', 'bf16', 'warp'),
           ('amx', 'bf16', 'official'), ('amx', 'bf16', 'warp')]


def load_frames(per_sequence: int) -> List[Tuple[np.ndarray, List]]:
    """(frames, boxes) of each shared sequence (first frames), or one procedural sequence."""
    if SEQUENCES.is_dir():
        out = []
        for folder in sorted(p for p in SEQUENCES.iterdir() if (p / 'groundtruth.txt').is_file()):
            boxes = read_groundtruth(folder / 'groundtruth.txt')[:per_sequence]
            frames = [read_rgb(p) for p in list_frames(folder)[:len(boxes)]]
            out.append((frames, boxes))
        return out
    sequence = ProceduralSequence(3, length=per_sequence, size=(720, 1280))
    frames = [sequence.frame(i) for i in range(per_sequence)]
    return [([f.image for f in frames], [tuple(f.box_xywh) if f.visible else None for f in frames])]


class Candidate:
    """One configuration's tracker, with what it measured so far."""

    def __init__(self, weights: str, backend: str, precision: str, crop: str, size: int,
                 threads: int) -> None:
        self.backend, self.crop = backend, crop
        self.tracker = Tracker.from_checkpoint(weights, backend=backend, precision=precision, threads=threads,
                                               search_size=size, crop=crop)
        # What really ran: 'amx' runs 'openvino' on CPUs without AMX, bf16 runs fp32 without bf16.
        self.backend, self.precision = self.tracker.backend.name, self.tracker.backend.precision
        self.times: List[float] = []
        self.boxes: List[Tuple[float, ...]] = []
        self.scores: List[np.ndarray] = []

    def track(self, frame: np.ndarray, prior) -> None:
        """Time one teacher-forced step and keep its box and score map."""
        start = time.perf_counter()
        result = self.tracker.track(frame, prior_xywh=prior)
        self.times.append(time.perf_counter() - start)
        self.boxes.append(result.box_xywh)
        self.scores.append(class_scores(self.tracker.head_outputs[0]))


def run(candidates: List[Candidate], data) -> None:
    """Each sequence through every configuration in turn.

    Interleaving by sequence lets the machine's drifting speed (this VM's timings wander by tens of
    percent over a minute) weigh on all configurations alike, while each still runs on warm caches.
    """
    for frames, truth in data:
        for candidate in candidates:
            candidate.tracker.init(frames[0], truth[0])
            for index in range(1, len(frames)):
                if truth[index - 1] is not None:
                    candidate.track(frames[index], truth[index - 1])


def print_rows(size: int, threads: int, candidates: List[Candidate]) -> None:
    """One table row per configuration, against the first (the torch fp32 reference)."""
    reference = candidates[0]
    ref_p50 = float(np.median(reference.times)) * 1e3
    for c in candidates:
        p50 = float(np.median(c.times)) * 1e3
        overlap = iou(np.asarray(c.boxes), np.asarray(reference.boxes))
        score_error = max(float(np.abs(a - b).max()) for a, b in zip(c.scores, reference.scores))
        print(f'{size:4d} {threads:3d} {c.backend:>12} {c.precision:>5} {c.crop:>8} {p50:7.1f} '
              f'{1000 / p50:6.1f} {ref_p50 / p50:6.2f} {overlap.mean():8.3f} '
              f'{(overlap >= 0.95).mean():8.3f} {score_error:13.4f}', flush=True)


def main() -> int:
    """Run every configuration and print the table."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--weights', default=str(DEFAULT_MODEL))
    parser.add_argument('--sizes', type=int, nargs='+', default=[320, 256])
    parser.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--frames', type=int, default=40, help='frames per sequence')
    args = parser.parse_args()
    data = load_frames(args.frames)
    print(f'weights {args.weights}; {sum(len(f) - 1 for f, _ in data)} frames; torch {torch.__version__}')
    print(f'{"size":>4} {"thr":>3} {"backend":>12} {"prec":>5} {"crop":>8} {"ms p50":>7} {"FPS":>6} '
          f'{"x ref":>6} {"mean IoU":>8} {"IoU>=.95":>8} {"max score err":>13}')
    for size in args.sizes:
        for threads in args.threads:
            candidates = []
            for backend, precision, crop in CONFIGS:
                try:
                    candidates.append(Candidate(args.weights, backend, precision, crop, size, threads))
                except Exception as exc:  # a backend missing here is reported, not fatal
                    print(f'{size:4d} {threads:3d} {backend:>12} {precision:>5} {crop:>8}  '
                          f'unavailable: {exc}')
            run(candidates, data)
            print_rows(size, threads, candidates)
    return 0


if __name__ == '__main__':
    sys.exit(main())
