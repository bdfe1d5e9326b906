"""OpenVINO for the backbone and head, one of the project's fused-neck kernels for the transformer neck.

The search graph is exported split in two (`layout='split'`): the backbone with the lateral convs, whose
P3, P4, P5 tokens go to the kernel, and the correlation head, which takes the kernel's fused P4 tokens.
A subclass names the kernel (`neck_class`) and the precision OpenVINO runs the rest in.
"""
from typing import Tuple, Type

import numpy as np

from ..kernels.fused_neck import FusedNeck
from ..models.siamtpn import SiamTPN
from .base import check_crop, InferenceBackend
from .export import exported_graphs
from .openvino_backend import CompiledGraphs, TemplateBranch


class FusedNeckBackend(InferenceBackend):
    """Backbone (OpenVINO) -> neck (a C kernel of ours) -> head (OpenVINO)."""

    neck_class: Type[FusedNeck] = FusedNeck

    def __init__(self, model: SiamTPN, template_size: int, search_size: int, threads: int = 1) -> None:
        sides = model.config.pyramid_sizes(search_size)
        self._neck = self.neck_class(model.fpn, sides, threads)  # first: it may be unavailable here
        graphs = CompiledGraphs(threads, self.precision)
        exported = exported_graphs(model, template_size, search_size, layout='split')
        paths, self.exported = exported.paths, exported.built
        backbone, head = graphs.compile(paths['backbone']), graphs.compile(paths['head'])
        self._template = TemplateBranch(graphs, paths['template'], template_size)
        self._backbone, self._crop = graphs.request_with_input(backbone, (1, search_size, search_size, 3))
        self._head, self._tokens = graphs.request_with_input(head, (1, sides[1] ** 2, self._neck.dim),
                                                             np.float32)

    def set_template(self, crop: np.ndarray) -> None:
        self._template.set_template(crop, self._head)

    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        np.copyto(self._crop[0], check_crop(crop, self._crop.shape[1], 'search'))
        self._backbone.infer()
        p3, p4, p5 = (self._backbone.get_output_tensor(i).data[0] for i in range(3))
        self._neck(p3, p4, p5, out=self._tokens[0])
        self._head.infer()
        return self._head.get_output_tensor(0).data[0].copy(), self._head.get_output_tensor(1).data[0].copy()
