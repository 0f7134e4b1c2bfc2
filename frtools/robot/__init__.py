"""Robot runs: ROS 1 / ROS 2 bags imported into contract logs (`frtools record --from-bag`)."""

from __future__ import annotations

from frtools.robot.depth_to_range import depth_to_ranges
from frtools.robot.importer import ImportConfig, ImportSummary, import_bags
from frtools.robot.mapping import BagMap, load_map
from frtools.robot.scan_to_range import scan_to_ranges

__all__ = ["BagMap", "ImportConfig", "ImportSummary", "depth_to_ranges", "import_bags",
           "load_map", "scan_to_ranges"]
