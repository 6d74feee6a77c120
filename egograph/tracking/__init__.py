"""3D multi-object tracking (Sec. 3.1.4): exact oriented-box IoU, Chamfer,
association (Eq. 4), track update (Eq. 5), merging (Eq. 6), and the
OSNOM-style baseline. See ``docs/tracking.md``."""

from egograph.tracking.tracker import Tracker

__all__ = ["Tracker", "OsnomTracker"]


def __getattr__(name: str):
    if name == "OsnomTracker":
        from egograph.tracking.osnom import OsnomTracker

        return OsnomTracker
    raise AttributeError(name)
