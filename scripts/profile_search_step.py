"""Where a search step's time goes: OpenVINO's per-node counters, torch's profiler, the AVX2 neck.

One thread (pin the process: `taskset -c 0`), the official size (the paper's network; weights do not
change the speed) at 320 px unless --weights and --size say otherwise. Prints, per part of the network
(backbone, lateral convs, the neck's attention / MLP / norms / layout changes, head), OpenVINO fp32's
summed node times (`PERF_COUNT`) and torch's self CPU times, then the AVX2 kernel's neck beside
OpenVINO's:

    taskset -c 0 .venv/bin/python scripts/profile_search_step.py [--runs 20]
"""
import argparse
import collections
import re
import sys
import time
from typing import Dict, Tuple

import numpy as np
import torch

from siamtpn_core import load_model, SiamTPN
from siamtpn_core.backends.export import exported_graphs
from siamtpn_core.backends.openvino_backend import import_openvino
from siamtpn_core.kernels.avx2_neck import Avx2Neck

# (part, pattern on a node's or module's name, searched in order; the first match names the part)
PARTS = [('head', r'head'), ('lateral convs', r'bottleneck|lateral'),
         ('neck: key/value reduction', r'attn[./_]?(sr|norm|avg|act)\b|/sr/|reduce'),
         ('neck: q, kv, proj', r'attn[./_]?(q|kv|proj)\b|/(q|kv|proj)/'),
         ('neck: MLP', r'mlp|fc1|fc2'), ('neck: LayerNorms', r'norm[123]'),
         ('neck: attention (QK, softmax, PV)', r'attn|softmax|Softmax'),
         ('neck: other (residual adds, layout)', r'fpn|rpn|block_l|neck'),
         ('backbone', r'backbone|stage|stem|conv1')]


def part_of(name: str) -> str:
    """Name the network part a node or module name belongs to."""
    return next((part for part, pattern in PARTS if re.search(pattern, name)), 'other')


def openvino_profile(model: SiamTPN, search_size: int,
                     runs: int) -> Tuple[Dict[str, float], Dict[str, float]]:
    """Mean ms per part and per node type of the fp32 search graph, from OpenVINO's counters."""
    ov = import_openvino()
    path = exported_graphs(model, model.config.template_size, search_size).paths['search']
    config = {'INFERENCE_NUM_THREADS': 1, 'NUM_STREAMS': 1, 'PERFORMANCE_HINT': 'LATENCY',
              'INFERENCE_PRECISION_HINT': 'f32', 'PERF_COUNT': True, 'ENABLE_HYPER_THREADING': False}
    compiled = ov.Core().compile_model(path, 'CPU', config)
    request = compiled.create_infer_request()
    side = model.config.feature_size(model.config.template_size)
    rng = np.random.default_rng(0)
    inputs = [rng.integers(0, 255, (1, search_size, search_size, 3), dtype=np.uint8),
              rng.standard_normal((1, model.config.width, side, side)).astype(np.float32)]
    parts: Dict[str, float] = collections.defaultdict(float)
    kinds: Dict[str, float] = collections.defaultdict(float)
    for run in range(runs + 2):
        request.infer(inputs)
        if run < 2:
            continue  # warm-up
        for node in request.get_profiling_info():
            ms = node.real_time.total_seconds() * 1e3 / runs
            parts[part_of(node.node_name)] += ms
            kinds[node.node_type] += ms if part_of(node.node_name).startswith('neck') else 0.0
    return parts, kinds


class SelfTimes:
    """Each module's own wall time (its total less its children's), summed per part of the network."""

    def __init__(self, model: torch.nn.Module) -> None:
        self.parts: Dict[str, float] = collections.defaultdict(float)
        self._stack: list = []  # [name, start, time in children]
        self._handles = []
        for name, module in model.named_modules():
            self._handles.append(module.register_forward_pre_hook(
                lambda _m, _i, name=name: self._enter(name)))
            self._handles.append(module.register_forward_hook(lambda _m, _i, _o: self._leave()))

    def _enter(self, name: str) -> None:
        self._stack.append([name, time.perf_counter(), 0.0])

    def _leave(self) -> None:
        name, start, children = self._stack.pop()
        elapsed = time.perf_counter() - start
        self.parts[part_of(name) if name else 'other'] += (elapsed - children) * 1e3
        if self._stack:
            self._stack[-1][2] += elapsed

    def remove(self) -> None:
        """Take the hooks off."""
        for handle in self._handles:
            handle.remove()


def torch_profile(model: SiamTPN, search_size: int,
                  runs: int) -> Tuple[Dict[str, float], Dict[str, float]]:
    """Mean ms per part (modules' own wall times) and per aten op (self CPU) of a torch search step."""
    torch.set_num_threads(1)
    image = torch.randn(1, 3, search_size, search_size)
    side = model.config.feature_size(model.config.template_size)
    template = torch.randn(1, model.config.width, side, side)
    with torch.no_grad():
        model.track(image, template)
        timer = SelfTimes(model)
        for _ in range(runs):
            model.track(image, template)
        timer.remove()
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as profiler:
            for _ in range(runs):
                model.track(image, template)
    parts = {part: ms / runs for part, ms in timer.parts.items()}
    ops = {event.key: event.self_cpu_time_total / 1e3 / runs for event in profiler.key_averages()}
    return parts, ops


def kernel_neck_ms(model: SiamTPN, search_size: int, runs: int) -> float:
    """Median ms of the AVX2 kernel's neck on the lateral convs' tokens of a random crop."""
    with torch.no_grad():
        features = list(model.backbone(torch.randn(1, 3, search_size, search_size)))
        maps = [conv(f) for conv, f in zip(model.fpn.bottleneck, features)]
    tokens = [m[0].flatten(1).T.contiguous().numpy() for m in maps]
    neck = Avx2Neck(model.fpn, [m.shape[-1] for m in maps])
    times = []
    for _ in range(runs + 2):
        start = time.perf_counter()
        neck(*tokens)
        times.append(time.perf_counter() - start)
    return float(np.median(times[2:])) * 1e3


def print_table(title: str, values: Dict[str, float], top: int = 0) -> None:
    """Rows of ms and share, largest first (the first `top` only, if given)."""
    total = sum(v for k, v in values.items() if not k.startswith('('))
    print(f'\n{title}: {total:.1f} ms')
    rows = sorted(values.items(), key=lambda item: -item[1])
    for key, ms in rows[:top or None]:
        share = f'{100 * ms / total:5.1f} %' if not key.startswith('(') else ''
        print(f'  {key:<44} {ms:8.2f} ms {share}')


def main() -> int:
    """Profile and print."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--weights', default='',
                        help='a checkpoint; default: the official size, random weights')
    parser.add_argument('--size', type=int, default=320)
    parser.add_argument('--runs', type=int, default=20)
    args = parser.parse_args()
    torch.manual_seed(0)
    model = load_model(args.weights) if args.weights else SiamTPN().eval()
    ov_parts, ov_kinds = openvino_profile(model, args.size, args.runs)
    print_table('OpenVINO fp32, per part (PERF_COUNT real time)', ov_parts)
    print_table("OpenVINO fp32, the neck's nodes by type", ov_kinds, top=12)
    torch_parts, torch_ops = torch_profile(model, args.size, args.runs)
    print_table('torch fp32, per part (leaf modules, wall)', torch_parts)
    print_table('torch fp32, self CPU per op', torch_ops, top=12)
    neck = kernel_neck_ms(model, args.size, args.runs)
    openvino_neck = sum(ms for part, ms in ov_parts.items() if part.startswith('neck'))
    print(f'\nneck: AVX2 kernel {neck:.1f} ms, OpenVINO fp32 nodes {openvino_neck:.1f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
