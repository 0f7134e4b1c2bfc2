"""LaserScan to the 90-ray field about the base's forward axis.

A robot's laser is rarely the base frame: the TurtleBot 4's RPLIDAR is turned 90 deg on its
mount, the Neato's points backwards and sits 10 cm behind the base origin. Each return is
therefore moved into the base frame first (full 3-D rotation, so an upside-down laser works
too), and only then binned by its bearing about the base with the minimum within each bearing's
sector (`depth_to_range.sector_minimum`). A full-circle scan thus keeps exactly the returns in
front of the base, wherever its own zero angle points.

"No return" comes in several spellings: inf (TurtleBot 4), 0.0 (Neato), NaN, anything below
range_min, and anything at or above range_max (the TurtleBot's RPLIDAR reports up to 19 m with
range_max 12 m; Stage and other simulated lasers report no return as exactly range_max, which
read as an obstacle would put a wall at range_max wherever the beam saw nothing). Each counts
as free space: the ray is projected to R_MAX along its direction, shows that its sector was
observed, and the sector reads R_MAX unless another return is nearer.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.robot.depth_to_range import sector_minimum
from frtools.robot.frames import Rigid


def scan_to_ranges(ranges: ArrayLike, *, angle_min: float, angle_increment: float,
                   range_min: float, range_max: float, laser_on_base: Rigid,
                   bearings_rad: NDArray[np.floating] = C.BEARINGS_RAD) -> NDArray[np.float32]:
    """(B, J) float32 metres of laser scans that share one geometry.

    ranges: (B, N) metres as logged (inf, 0, NaN, < range_min, >= range_max: no return).
    angle_min, angle_increment: radians of ray 0 and the step, in the laser frame.
    laser_on_base: T_base_laser. bearings_rad: (J,) sector centres about the base's x axis.
    """
    r = np.asarray(ranges, dtype=np.float64)
    if r.ndim == 1:
        r = r[None]
    angles = angle_min + angle_increment * np.arange(r.shape[1], dtype=np.float64)
    valid = np.isfinite(r) & (r > 0.0) & (r >= range_min) & (r < range_max)
    rr = np.where(valid, r, C.R_MAX)
    local = np.stack([rr * np.cos(angles), rr * np.sin(angles), np.zeros_like(rr)], axis=-1)
    pts = local @ laser_on_base.rot.T + laser_on_base.trans  # (B, N, 3) base frame
    bearing = np.arctan2(pts[..., 1], pts[..., 0])
    dist = np.hypot(pts[..., 0], pts[..., 1])
    return sector_minimum(bearing, dist, hit=valid, bearings_rad=bearings_rad)
