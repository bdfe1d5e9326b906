"""Hand-written CPU kernels, compiled on first use; see `amx_neck` for the one there is."""
