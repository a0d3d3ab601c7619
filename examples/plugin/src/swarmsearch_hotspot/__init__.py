"""An example swarmsearch planner plugin (see planner.py and docs/plugins.md)."""

from .planner import HotspotParams, HotspotPlanner

__all__ = ["HotspotParams", "HotspotPlanner"]
__version__ = "0.1.0"
