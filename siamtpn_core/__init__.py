"""SiamTPN network, checkpoints and tracker; knows nothing of ROS."""
from .errors import (CheckpointError, InvalidBoxError, InvalidImageError, NotInitializedError,
                     SiamTPNError)
from .models.config import SiamTPNConfig
from .models.siamtpn import SiamTPN
from .tracker import Tracker, TrackerConfig, TrackResult, TrackState, load_model

__all__ = ['CheckpointError', 'InvalidBoxError', 'InvalidImageError', 'NotInitializedError',
           'SiamTPN', 'SiamTPNConfig', 'SiamTPNError', 'Tracker', 'TrackerConfig', 'TrackResult',
           'TrackState', 'load_model']
