"""OpenVINO fp32 for the backbone and head, the project's AVX2 + FMA kernel for the transformer neck.

fp32 throughout, so it matches the torch reference to summation order. `threads` applies to OpenVINO;
the kernel runs the neck on the caller's thread.
"""
from ..kernels.avx2_neck import Avx2Neck
from .fused_neck_backend import FusedNeckBackend


class Avx2Backend(FusedNeckBackend):
    """Backbone (OpenVINO) -> neck (AVX2 kernel) -> head (OpenVINO), fp32."""

    name = 'avx2'
    precision = 'fp32'
    neck_class = Avx2Neck
