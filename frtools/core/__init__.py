"""The shared vocabulary of every stage, numpy only: the scene data model and its JSON
(`scene`), the analytic planar geometry of a scene (`geometry`), and the controller interface
with its observation and command records (`control`).

Beside this package the bottom floor holds the top-level modules constants, errors, seeding,
features, console and executor.
"""

from __future__ import annotations

from frtools.core.control import (
                                  Controller,
                                  ControlOutput,
                                  DecisionRecord,
                                  ForecastRecord,
                                  Observation,
                                  Privileged,
)
from frtools.core.geometry import path_length_m, planar_ranges, ray_hits, surface_distance
from frtools.core.scene import (
                                  ROLES,
                                  SCENE_SCHEMA_VERSION,
                                  SHAPES,
                                  Obstacle,
                                  ObstacleArrays,
                                  Scene,
                                  Segment,
                                  as_scene,
)

__all__ = ["ROLES", "SCENE_SCHEMA_VERSION", "SHAPES", "ControlOutput", "Controller",
           "DecisionRecord", "ForecastRecord", "Observation", "Obstacle", "ObstacleArrays",
           "Privileged", "Scene", "Segment", "as_scene", "path_length_m", "planar_ranges",
           "ray_hits", "surface_distance"]
