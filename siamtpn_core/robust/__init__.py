"""`tracker_mode: robust`: a trusted state, re-detection, distractor handling and ego-motion."""
from typing import Dict, Type

from ..tracker import Tracker
from .ego_motion import CameraView, transfer_box
from .quality import QualitySettings
from .tracker import RobustConfig, RobustTracker

TRACKER_MODES: Dict[str, Type[Tracker]] = {'official': Tracker, 'robust': RobustTracker}

__all__ = ['CameraView', 'QualitySettings', 'RobustConfig', 'RobustTracker', 'TRACKER_MODES',
           'transfer_box']
