"""Errors raised by siamtpn_core; all are ValueError subclasses so callers can catch one type."""


class SiamTPNError(ValueError):
    """Base of every error siamtpn_core raises for bad input."""


class CheckpointError(SiamTPNError):
    """A checkpoint is missing, unreadable, unsafe or does not fit the network."""


class InvalidImageError(SiamTPNError):
    """An image has the wrong type, shape or size."""


class InvalidBoxError(SiamTPNError):
    """A box is not finite, not positive or lies outside the image."""


class NotInitializedError(SiamTPNError):
    """`track()` was called before `init()`."""


class KernelUnavailableError(SiamTPNError):
    """A kernel of ours cannot run here: no compiler, a failed build, a CPU or model it does not support."""
