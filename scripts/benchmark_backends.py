"""Per-frame `Tracker.track()` (crop, network, decode) for every backend and precision, against fp32 torch.

Teacher forcing: every frame is searched from the previous frame's ground-truth box, so all backends see
the same crops and their boxes can be compared frame by frame with the torch fp32 reference (whose
network is the official one). Prints FPS, the speed-up over the reference, and the agreement: mean IoU of
the boxes and the share of frames at IoU >= 0.95 (meaningful with trained weights), and the largest
score-map error (what random weights can show); `start s` is the time to build the tracker (* where
it exported or quantized, else all came from the cache). NanoTrack v2 (OpenCV's TrackerNano, one thread) runs
interleaved with them on the same frames, tracking on its own (OPE): its FPS is comparable, its boxes
are not.

Each model runs at its size: by default the shipped models (default and fast) at their own and, where
../shared has it, the official-format checkpoint (the paper's network size, random weights: speed only)
at 320 px.

    taskset -c 0 .venv/bin/python scripts/benchmark_backends.py [--models LABEL=CKPT:SIZE ...] [--threads 1 2]
        [--configs torch:fp32 openvino:fp32 avx2:fp32 ...]
"""
import argparse
import os
import pathlib
import sys
import time
import warnings
from typing import List, Optional, Tuple

import cv2
import numpy as np
import torch

from siamtpn_core import Tracker
from siamtpn_core.backends.auto import cpu_kind
from siamtpn_core.checkpoint import DEFAULT_MODEL, FAST_MODEL
from siamtpn_core.evaluation.metrics import iou
from siamtpn_core.evaluation.trackers import OpenCvSequenceTracker, TrackerUnavailable
from siamtpn_core.kernels.build import cpu_flags
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_core.tracker import class_scores

SHARED = pathlib.Path(__file__).resolve().parents[2] / 'shared'
SEQUENCES = SHARED / 'data' / 'sequences'
OFFICIAL = SHARED / 'reference' / 'official_siamtpn' / 'SiamTPN_ep0100.pth.tar'
CONFIGS = [('torch', 'fp32', 'official'), ('onnxruntime', 'fp32', 'official'),
           ('onnxruntime', 'int8', 'official'), ('openvino', 'fp32', 'official'),
           ('openvino', 'bf16', 'official'), ('openvino', 'int8', 'official'), ('openvino', 'int8', 'warp'),
           ('amx', 'bf16', 'official'), ('amx', 'bf16', 'warp'), ('avx2', 'fp32', 'official')]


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
        sizes = {'search_size': size} if size else {}
        began = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)  # amx on CPUs without AMX: says so below
            self.tracker = Tracker.from_checkpoint(weights, backend=backend, precision=precision,
                                                   threads=threads, crop=crop, **sizes)
        # What really ran: 'amx' runs 'openvino' on CPUs without AMX, bf16 runs fp32 without bf16.
        self.backend, self.precision = self.tracker.backend.name, self.tracker.backend.precision
        # The start: loading, exporting and quantizing (marked *) or taking both from the cache.
        engine = self.tracker.backend
        built = getattr(engine, 'exported', False) or getattr(engine, 'quantized', False)
        self.start = f'{time.perf_counter() - began:6.1f}{"*" if built else " "}'
        self.times: List[float] = []
        self.boxes: List[Tuple[float, ...]] = []
        self.scores: List[np.ndarray] = []

    def init(self, frame: np.ndarray, box) -> None:
        """Take the template."""
        self.tracker.init(frame, box)

    def track(self, frame: np.ndarray, prior) -> None:
        """Time one teacher-forced step and keep its box and score map."""
        start = time.perf_counter()
        result = self.tracker.track(frame, prior_xywh=prior)
        self.times.append(time.perf_counter() - start)
        self.boxes.append(result.box_xywh)
        self.scores.append(class_scores(self.tracker.head_outputs[0]))


class PeerCandidate:
    """NanoTrack v2 on the same frames, timed the same way; it tracks on its own (no prior)."""

    backend, precision, crop, start = 'NanoTrack v2', 'fp32', 'own', '      - '

    def __init__(self, nanotrack_dir: str) -> None:
        self.tracker = OpenCvSequenceTracker('nanotrack', nanotrack_dir)
        self.times: List[float] = []

    def init(self, frame: np.ndarray, box) -> None:
        """Initialise on the first frame's box."""
        self.tracker.init(frame, box)

    def track(self, frame: np.ndarray, prior) -> None:
        """Time one update."""
        start = time.perf_counter()
        self.tracker.update(frame)
        self.times.append(time.perf_counter() - start)


def run(candidates: list, data) -> None:
    """Each sequence through every configuration in turn.

    Interleaving by sequence lets the machine's drifting speed (this VM's timings wander by tens of
    percent over a minute) weigh on all configurations alike, while each still runs on warm caches.
    """
    for frames, truth in data:
        for candidate in candidates:
            candidate.init(frames[0], truth[0])
            for index in range(1, len(frames)):
                if truth[index - 1] is not None:
                    candidate.track(frames[index], truth[index - 1])


def print_rows(label: str, size: int, threads: int, candidates: list) -> None:
    """One table row per configuration, against the first (the torch fp32 reference)."""
    reference = candidates[0]
    ref_p50 = float(np.median(reference.times)) * 1e3
    for c in candidates:
        p50 = float(np.median(c.times)) * 1e3
        agreement = '         -        -             -'
        if hasattr(c, 'boxes'):
            overlap = iou(np.asarray(c.boxes), np.asarray(reference.boxes))
            score_error = max(float(np.abs(a - b).max()) for a, b in zip(c.scores, reference.scores))
            agreement = f'{overlap.mean():8.3f} {(overlap >= 0.95).mean():8.3f} {score_error:13.4f}'
        print(f'{label:>9} {size:4d} {threads:3d} {c.backend:>12} {c.precision:>5} {c.crop:>8} {c.start} '
              f'{p50:7.2f} {1000 / p50:6.1f} {ref_p50 / p50:6.2f} {agreement}', flush=True)


def parse_model(spec: str) -> Tuple[str, str, int]:
    """'LABEL=CKPT:SIZE' (SIZE 0: the checkpoint's own) to (label, path, size)."""
    label, _, rest = spec.rpartition('=')
    path, _, size = rest.rpartition(':')
    return label or pathlib.Path(path).name.split('.')[0], path, int(size)


def configs(chosen: Optional[List[str]] = None) -> list:
    """CONFIGS (those `chosen` as 'backend:precision', if given); with oneDNN capped only those it caps.

    The cap (ONEDNN_MAX_CPU_ISA, to emulate an older CPU) reaches OpenVINO's and torch's oneDNN kernels;
    ONNX Runtime's MLAS, our AMX kernel and OpenVINO's bf16 choice (taken from the real CPU) ignore it,
    so their figures would be the real CPU's. The avx2 backend stays: its kernel is AVX2 code anyway and
    its OpenVINO part is capped.
    """
    listed = [c for c in CONFIGS if chosen is None or f'{c[0]}:{c[1]}' in chosen]
    if not os.environ.get('ONEDNN_MAX_CPU_ISA'):
        return listed
    return [c for c in listed if c[0] in ('torch', 'openvino', 'avx2') and c[1] != 'bf16']


def candidates_for(path: str, size: int, threads: int, label: str, nanotrack_dir: str,
                   chosen: Optional[List[str]] = None) -> list:
    """Every configuration that builds here (and NanoTrack v2 where its files are), others reported."""
    out = []
    for backend, precision, crop in configs(chosen):
        try:
            out.append(Candidate(path, backend, precision, crop, size, threads))
        except Exception as exc:  # a backend missing here is reported, not fatal
            print(f'{label:>9} {size:4d} {threads:3d} {backend:>12} {precision:>5} {crop:>8}  '
                  f'unavailable: {exc}')
    if os.environ.get('ONEDNN_MAX_CPU_ISA'):
        return out  # OpenCV's own kernels are not capped
    try:
        out.append(PeerCandidate(nanotrack_dir))
    except TrackerUnavailable as exc:
        print(f'NanoTrack v2 unavailable: {exc}')
    return out


def describe_cpu() -> str:
    """Name the CPU, its kind and the features that decide the kind."""
    name: Optional[str] = None
    try:
        with open('/proc/cpuinfo') as info:
            name = next(line.split(':', 1)[1].strip() for line in info if line.startswith('model name'))
    except (OSError, StopIteration):
        pass
    flags = sorted(cpu_flags() & {'avx2', 'avx512f', 'avx512_vnni', 'avx512_bf16', 'amx_bf16', 'amx_int8'})
    limit = os.environ.get('ONEDNN_MAX_CPU_ISA')
    return (f'{name or "unknown CPU"}; kind {cpu_kind().name}; {" ".join(flags)}'
            + (f'; oneDNN capped at {limit} (emulation)' if limit else ''))


def main() -> int:
    """Run every configuration and print the table."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    defaults = [f'default={DEFAULT_MODEL}:0'] + ([f'fast={FAST_MODEL}:0'] if FAST_MODEL.is_file() else [])
    defaults += [f'official={OFFICIAL}:320'] if OFFICIAL.is_file() else []
    parser.add_argument('--models', nargs='+', default=defaults, metavar='LABEL=CKPT:SIZE')
    parser.add_argument('--threads', type=int, nargs='+', default=[1])
    parser.add_argument('--frames', type=int, default=40, help='frames per sequence')
    parser.add_argument('--nanotrack-dir', default=str(SHARED / 'peers' / 'nanotrack_v2'))
    parser.add_argument('--configs', nargs='+', metavar='BACKEND:PRECISION',
                        help='only these (torch:fp32 first: the reference); default: all')
    args = parser.parse_args()
    cv2.setNumThreads(1)
    data = load_frames(args.frames)
    print(f'{describe_cpu()}\n{sum(len(f) - 1 for f, _ in data)} frames; torch {torch.__version__}')
    print(f'{"model":>9} {"size":>4} {"thr":>3} {"backend":>12} {"prec":>5} {"crop":>8} {"start s":>8} '
          f'{"ms p50":>7} '
          f'{"FPS":>6} {"x ref":>6} {"mean IoU":>8} {"IoU>=.95":>8} {"max score err":>13}')
    for label, path, size in (parse_model(spec) for spec in args.models):
        for threads in args.threads:
            candidates = candidates_for(path, size, threads, label, args.nanotrack_dir, args.configs)
            run(candidates, data)
            print_rows(label, size or candidates[0].tracker.config.search_size, threads, candidates)
    return 0


if __name__ == '__main__':
    sys.exit(main())
