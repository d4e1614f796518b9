"""liptrack: real-time lip tracking for synthetic face animation (bpy-free core).

After Luthon & Beaumesnil, *Real-Time Liptracking for Synthetic Face Animation
with Feedback Loop*, VISAPP 2006.
"""

from .analysis.tracker import FrameResult, Tracker, TrackerParams
from .io.footage import Footage, FootageError, open_footage
from .names import PAPER_POINTS, POINT_NAMES

__all__ = [
    "Footage",
    "FootageError",
    "FrameResult",
    "PAPER_POINTS",
    "POINT_NAMES",
    "Tracker",
    "TrackerParams",
    "open_footage",
]
__version__ = "0.1.0"
