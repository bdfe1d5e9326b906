"""Export of the two inference graphs to ONNX (fixed shapes, uint8 input), cached on disk.

The template graph maps a uint8 (1, T, T, 3) RGB crop to the template feature; the search graph maps a
uint8 (1, S, S, 3) crop and that feature to class logits and ltrb boxes. Normalisation is inside the
graphs, so the crop goes in as it comes out of the cropper. Exports are cached under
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
from typing import Tuple

import torch
from torch import nn

from ..models.siamtpn import SiamTPN
from .base import IMAGENET_MEAN, IMAGENET_STD
from .export_graph import ExportFeatures

OPSET = 17
CACHE_FORMAT = 4  # 3: graphs built by export_graph (interleave, P3 as a map); 4: stage outputs unshuffled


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


def cache_root() -> pathlib.Path:
    """Where exports are cached."""
    return pathlib.Path(os.environ.get('SIAMTPN_CACHE', pathlib.Path.home() / '.cache' / 'siamtpn_ros'))


def _export(model: SiamTPN, template_size: int, search_size: int, folder: pathlib.Path) -> None:
    model = model.eval()
    template = torch.zeros(1, template_size, template_size, 3, dtype=torch.uint8)
    search = torch.zeros(1, search_size, search_size, 3, dtype=torch.uint8)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter('ignore', torch.jit.TracerWarning)  # shapes are fixed by design
        template_graph, search_graph = TemplateGraph(model), SearchGraph(model)
        feature = template_graph(template)
        torch.onnx.export(template_graph, (template,), str(folder / 'template.onnx'),
                          opset_version=OPSET, input_names=['crop'], output_names=['feature'], dynamo=False)
        torch.onnx.export(search_graph, (search, feature), str(folder / 'search.onnx'),
                          opset_version=OPSET, input_names=['crop', 'template'], output_names=['cls', 'box'],
                          dynamo=False)


def _valid(folder: pathlib.Path, key: dict) -> bool:
    meta = folder / 'meta.json'
    try:
        recorded = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    if recorded.get('key') != key:
        return False
    return all((folder / name).is_file() and file_digest(str(folder / name)) == digest
               for name, digest in recorded.get('files', {}).items()) and len(recorded.get('files', {})) == 2


def exported_graphs(model: SiamTPN, template_size: int, search_size: int) -> Tuple[str, str, bool]:
    """Paths of the template and search ONNX files; exports (again) when the cache lacks a valid entry.

    Returns (template path, search path, whether an export ran).
    """
    digest = model_digest(model)
    key = {'format': CACHE_FORMAT, 'model': digest, 'template_size': template_size,
           'search_size': search_size, 'opset': OPSET, 'torch': torch.__version__}
    folder = cache_root() / f'{digest[:16]}-t{template_size}-s{search_size}'
    exported = False
    if not _valid(folder, key):
        folder.parent.mkdir(parents=True, exist_ok=True)
        staging = pathlib.Path(tempfile.mkdtemp(prefix='export-', dir=folder.parent))
        try:
            _export(model, template_size, search_size, staging)
            files = {name: file_digest(str(staging / name)) for name in ('template.onnx', 'search.onnx')}
            (staging / 'meta.json').write_text(json.dumps({'key': key, 'files': files}, indent=2))
            shutil.rmtree(folder, ignore_errors=True)
            os.replace(staging, folder)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        exported = True
    return str(folder / 'template.onnx'), str(folder / 'search.onnx'), exported
