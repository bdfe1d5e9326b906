"""Export of the inference graphs to ONNX (fixed shapes, uint8 input), cached on disk.

The template graph maps a uint8 (1, T, T, 3) RGB crop to the template feature; the search graph maps a
uint8 (1, S, S, 3) crop and that feature to class logits and ltrb boxes. The 'split' layout cuts the
search graph around the neck, for a backend that runs the neck itself: the backbone graph maps the crop
to the neck's lateral P3, P4, P5 tokens (1, side^2, width), the head graph the fused P4 tokens and the
template feature to logits and boxes. Normalisation is inside the graphs, so the crop goes in as it
comes out of the cropper. Exports are cached under
`$SIAMTPN_CACHE` (default ~/.cache/siamtpn_ros), keyed by the checkpoint's digest and the shapes;
a cache entry whose files do not match its recorded digests is rebuilt.
"""
import hashlib
import json
import os
import pathlib
import shutil
import tempfile
import warnings
from typing import Dict, Tuple

import torch
from torch import nn

from ..cache import cache_root
from ..models.siamtpn import SiamTPN
from .base import IMAGENET_MEAN, IMAGENET_STD
from .export_graph import ExportFeatures

OPSET = 17
CACHE_FORMAT = 5  # 3: export_graph (interleave, P3 as a map); 4: stages unshuffled; 5: layouts


class _Normalise(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.register_buffer('scale', 1.0 / (255.0 * torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)))
        self.register_buffer('shift', -torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) / torch.tensor(
            IMAGENET_STD).view(1, 3, 1, 1))

    def forward(self, crop: torch.Tensor) -> torch.Tensor:
        return crop.permute(0, 3, 1, 2).float() * self.scale + self.shift


class TemplateGraph(nn.Module):
    """uint8 NHWC template crop -> template feature."""

    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        self.normalise, self.features = _Normalise(), ExportFeatures(model)

    def forward(self, crop: torch.Tensor) -> torch.Tensor:
        return self.features(self.normalise(crop))


class SearchGraph(nn.Module):
    """uint8 NHWC search crop and template feature -> class logits (1, HW, 2), ltrb (1, HW, 4)."""

    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        self.normalise, self.features, self.head = _Normalise(), ExportFeatures(model), model.head

    def forward(self, crop: torch.Tensor, template: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.features(self.normalise(crop)), template)


class BackboneGraph(nn.Module):
    """uint8 NHWC search crop -> the neck's lateral P3, P4, P5 as tokens (1, side^2, width) each."""

    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        features = ExportFeatures(model)
        self.normalise, self.backbone, self.lateral = _Normalise(), features.backbone, features.neck.lateral

    def forward(self, crop: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        maps = self.backbone(self.normalise(crop))
        p3, p4, p5 = (conv(f).flatten(2).transpose(1, 2) for conv, f in zip(self.lateral, maps))
        return p3, p4, p5


class HeadGraph(nn.Module):
    """Fused P4 tokens (1, side^2, width) and template feature -> class logits, ltrb boxes."""

    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        self.head = model.head

    def forward(self, tokens: torch.Tensor, template: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        b, n, c = tokens.shape
        side = int(n ** 0.5)
        return self.head(tokens.transpose(1, 2).reshape(b, c, side, side), template)


# layout -> the graphs it exports
LAYOUTS: Dict[str, Tuple[str, ...]] = {'whole': ('template', 'search'),
                                       'split': ('template', 'backbone', 'head')}


def file_digest(path: str) -> str:
    """sha256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, 'rb') as handle:
        for block in iter(lambda: handle.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def model_digest(model: SiamTPN) -> str:
    """sha256 over the model's configuration and weights (what an export depends on)."""
    digest = hashlib.sha256(repr(model.config).encode())
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def _export(model: SiamTPN, template_size: int, search_size: int, layout: str, folder: pathlib.Path) -> None:
    model = model.eval()
    template = torch.zeros(1, template_size, template_size, 3, dtype=torch.uint8)
    search = torch.zeros(1, search_size, search_size, 3, dtype=torch.uint8)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter('ignore', torch.jit.TracerWarning)  # shapes are fixed by design
        template_graph = TemplateGraph(model)
        feature = template_graph(template)
        graphs = {'template': (template_graph, (template,), ['crop'], ['feature'])}
        if layout == 'whole':
            graphs['search'] = (SearchGraph(model), (search, feature), ['crop', 'template'], ['cls', 'box'])
        else:
            backbone = BackboneGraph(model)
            tokens = backbone(search)[1]
            graphs['backbone'] = (backbone, (search,), ['crop'], ['p3', 'p4', 'p5'])
            graphs['head'] = (HeadGraph(model), (tokens, feature), ['tokens', 'template'], ['cls', 'box'])
        for name, (graph, inputs, input_names, output_names) in graphs.items():
            torch.onnx.export(graph, inputs, str(folder / f'{name}.onnx'), opset_version=OPSET,
                              input_names=input_names, output_names=output_names, dynamo=False)


def _valid(folder: pathlib.Path, key: dict) -> bool:
    meta = folder / 'meta.json'
    try:
        recorded = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    if recorded.get('key') != key:
        return False
    files = recorded.get('files', {})
    return sorted(files) == sorted(f'{name}.onnx' for name in LAYOUTS[key['layout']]) and all(
        (folder / name).is_file() and file_digest(str(folder / name)) == digest
        for name, digest in files.items())


def exported_graphs(model: SiamTPN, template_size: int, search_size: int,
                    layout: str = 'whole') -> Tuple[Dict[str, str], bool]:
    """Paths of the layout's ONNX files by graph name; exports (again) when the cache lacks a valid entry.

    Returns ({graph name: path}, whether an export ran).
    """
    digest = model_digest(model)
    key = {'format': CACHE_FORMAT, 'model': digest, 'template_size': template_size,
           'search_size': search_size, 'layout': layout, 'opset': OPSET, 'torch': torch.__version__}
    folder = cache_root() / f'{digest[:16]}-t{template_size}-s{search_size}-{layout}'
    names = [f'{name}.onnx' for name in LAYOUTS[layout]]
    exported = False
    if not _valid(folder, key):
        folder.parent.mkdir(parents=True, exist_ok=True)
        staging = pathlib.Path(tempfile.mkdtemp(prefix='export-', dir=folder.parent))
        try:
            _export(model, template_size, search_size, layout, staging)
            files = {name: file_digest(str(staging / name)) for name in names}
            (staging / 'meta.json').write_text(json.dumps({'key': key, 'files': files}, indent=2))
            shutil.rmtree(folder, ignore_errors=True)
            os.replace(staging, folder)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        exported = True
    return {name: str(folder / f'{name}.onnx') for name in LAYOUTS[layout]}, exported
