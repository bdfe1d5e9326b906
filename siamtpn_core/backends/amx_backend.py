"""OpenVINO bf16 for the backbone and head, the project's AMX kernel for the transformer neck.

OpenVINO spends about two thirds of a bf16 search step in the neck (~150 small nodes); the kernel in
`siamtpn_core.kernels.neck_amx` runs it in about 60 % of that time on one core. `threads` applies to
both: OpenVINO's inference threads, and the kernel's (the caller's and threads - 1 workers).
"""
from ..kernels.amx_neck import AmxNeck
from .fused_neck_backend import FusedNeckBackend


class AmxBackend(FusedNeckBackend):
    """Backbone (OpenVINO) -> neck (AMX kernel) -> head (OpenVINO), bf16 products throughout."""

    name = 'amx'
    precision = 'bf16'
    neck_class = AmxNeck
