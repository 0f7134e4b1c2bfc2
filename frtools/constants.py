"""The numbers every part of frtools shares (docs/format.md, section 1; paper sections 3-4).

Import from here; never restate one of these values elsewhere.
"""

from __future__ import annotations

import numpy as np

SCHEMA_VERSION = 2
"""Version of the log and table contract, bumped whenever the meaning of a topic or column
changes."""

# --- Range fields -------------------------------------------------------------------------------
R_MAX = 6.0
"""Range clip in metres; a ray that hits nothing reads R_MAX."""
DEPTH_MIN = 0.1
DEPTH_MAX = 6.0
"""Camera depth clip, metres."""

J = 90
"""Bearings of a range field over [-45, +45] deg."""
FIELD_HALF_DEG = 45.0
BEARING_STEP_DEG = 1.0
BEARINGS_DEG = -FIELD_HALF_DEG + (np.arange(J) + 0.5) * BEARING_STEP_DEG
"""(90,) ascending; index 0 is the rightmost ray (REP-103: x forward, y left, yaw CCW)."""
BEARINGS_RAD = np.deg2rad(BEARINGS_DEG)
J11 = 11
BEARINGS11_DEG = np.linspace(-FIELD_HALF_DEG, FIELD_HALF_DEG, J11)
"""(11,) the ABS-compatible perception head, 9 deg apart."""
BEARINGS11_RAD = np.deg2rad(BEARINGS11_DEG)
CENTER = slice(40, 50)
"""Center bearings j = 40..49 (0-based; the paper's 41..50)."""
LEFT = slice(50, 90)
"""Bearings left of the center block (positive angles)."""
RIGHT = slice(0, 40)
"""Bearings right of the center block (negative angles)."""

# --- Time -----------------------------------------------------------------------------------------
K = 10
"""Forecast steps."""
DT = 0.05
"""Seconds between forecast steps and between frames of the 20 Hz grid."""
DT_NS = 50_000_000
HISTORY = 5
"""Range fields in a history: t-0.20, ..., t, oldest first."""
HISTORY_STEPS = np.arange(-(HISTORY - 1), 1)
"""(5,) frame offsets of the history from the anchor, in DT steps, oldest first: -4 .. 0."""
FUTURE_STEPS = np.arange(1, K + 1)
"""(10,) frame offsets of the forecast steps and labels, in DT steps: 1 .. 10."""
HORIZON_S = K * DT
PHYSICS_HZ = 200
CONTROL_HZ = 50
FRAME_HZ = 20
"""Depth, range and planning rate."""

# --- Camera ---------------------------------------------------------------------------------------
CAM_WIDTH = 160
CAM_HEIGHT = 90
CAM_HFOV_DEG = 102.0

# --- Robot and planner ----------------------------------------------------------------------------
R_ROBOT = 0.35
"""Footprint radius, metres."""
M_C = 0.12
"""Clearance margin, metres."""
T_R = 0.18
"""Reaction time of eq. safe-speed, seconds."""
A_B = 2.0
"""Braking acceleration of eq. safe-speed, m/s^2."""
VX_MAX = 1.9
VY_MAX = 0.8
PROXIMITY_CLEARANCE = 0.58
"""Corridor clearance (m) at or below which a step counts toward predicted proximity."""
LEARNED_RANGE_GATE = 5.0
"""The planner uses the forecast only when the minimum observed range is below this (m)."""

# --- Episodes -------------------------------------------------------------------------------------
EPISODE_S = 12.0
GOAL_RADIUS = 0.65

# --- Labels (section 3) -------------------------------------------------------------------------
ENCOUNTER_RANGE = 1.65
"""encounter: any future label range below this (m)."""
TRIGGER_CENTER = 0.8
"""trigger: center minimum over the horizon below this (m) ..."""
TRIGGER_OVERALL = 0.538
"""... or overall minimum over the horizon at or below this (m)."""

# --- Context features a_t (eq. aux) ---------------------------------------------------------------
CONTEXT_DIM = 6
VEL_CLIP = 3.0
RATE_CLIP = 6.0
"""Per-bearing closing rate clip, m/s."""
TAU_CLIP = 10.5
"""Time-to-contact clip, seconds; also the value of a ray that is not closing."""

STRATA = ("static", "dynamic", "high_dynamic", "robot")
LABEL_SOURCES = ("geometry", "observed")
