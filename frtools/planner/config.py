"""The planner's open values (pipelines/planner.toml) as a frozen, typed config.

Every key of the TOML file is required and unknown keys are rejected, so a typo cannot silently
fall back to a default; the reasons for each value are comments in the TOML file.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from frtools import constants as C
from frtools.config import Wording, coerce, read_toml, spec
from frtools.core.kalman import KalmanConfig

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "pipelines" / "planner.toml"
"""pipelines/planner.toml of the source tree (the package is installed editable)."""


@dataclass(frozen=True)
class SpeedConfig:
    """Speed selection along a heading."""

    window_half_deg: float
    """Half-width of the radial window around a heading for c_mk, degrees."""
    proximity_speed_factor: float
    """Speed factor along a heading flagged with predicted proximity."""
    risk_speed_slowdown: float
    """While the risk profile is on, the speed is capped at vx_max * (1 - slowdown * level)."""
    risk_memory_s: float
    """Time constant (s) of the held risk level's decay."""
    risk_release_fraction: float
    """The profile turns off once the held level is below this fraction of the threshold."""
    goal_speed_gain: float
    """v <= gain * distance to goal, 1/s."""
    realign_speed_mps: float
    """Translation speed cap while realigning toward a goal outside the field."""
    current_proximity_m: float
    """Current corridor clearance at or below which braking is requested, metres."""
    brake_yield_mps: float
    """Lateral speed toward the freer side while braking, m/s."""
    backoff_mps: float
    """Backward speed of a braking robot that a forecast obstacle would hit standing and whose
    slides meet it no later (m/s); 0: it never backs away."""
    leave_following_slide: float
    """1: a braking slide kept from the last tick is given up where the range history sees the
    blocking surface drift the same way faster than DRIFT_MPS (the robot would follow a crosser
    along its path), so the slide goes behind it; 0: kept while it meets nothing."""


@dataclass(frozen=True)
class YawConfig:
    """The goal-alignment yaw rule."""

    yaw_gain: float
    """wz = gain * goal bearing (rad/s per rad)."""
    wz_max_rps: float
    """Yaw-rate limit, rad/s."""
    heading_blend: float
    """Share of the chosen heading in the yaw aim (the rest is the goal bearing)."""


@dataclass(frozen=True)
class RateLimits:
    """Command rate limits, applied per 0.05 s tick."""

    ax_accel: float
    """Forward acceleration, m/s^2."""
    ax_decel: float
    """Forward deceleration, m/s^2."""
    ay: float
    """Lateral acceleration, m/s^2."""
    ayaw: float
    """Yaw acceleration, rad/s^2."""


@dataclass(frozen=True)
class UtilityWeights:
    """Weights and scales of the candidate utility."""

    w_goal: float
    progress_horizon_s: float
    w_clearance: float
    clearance_cap_m: float
    w_risk: float
    w_side: float
    side_scale_m: float
    side_memory_s: float
    w_proximity_term: float
    w_trend: float
    w_proximity_flag: float
    w_open: float
    open_range_m: float
    w_yield: float
    w_heading_change: float
    w_switch: float
    confirm_switch: float
    """1: a new heading is taken on the second tick running that it is the best (unless the
    previous one must be left now); 0: at once (frtools/planner/hysteresis.py)."""
    w_command_change: float


@dataclass(frozen=True)
class YieldingConfig:
    """The conflict test of candidate motions against the forecast (frtools/planner/motion.py)."""

    conflict_radius_m: float
    """A forecast obstacle point this close to the rolled-out robot position is a conflict."""
    slow_fraction: float
    """The reduced-speed candidate along each heading, as a fraction of its speed bound."""
    w_conflict: float
    """Utility penalty of a conflict at the first step (falling linearly to the horizon)."""


@dataclass(frozen=True)
class MemoryConfig:
    """Returns that have left the field of view, kept as static obstacles
    (frtools/planner/memory.py)."""

    horizon_s: float
    """A point not seen inside the field for this long (s) is forgotten."""
    range_m: float
    """Returns further than this (m) are not remembered."""


@dataclass(frozen=True)
class ValidityConfig:
    """The check of a learned forecast against the auxiliary Cartesian filter."""

    disagreement_m: float
    """Mean |c_forecast - c_filter| above which the forecast is not used, metres."""
    cap_m: float
    """Window minima are saturated here before comparing, metres."""


@dataclass(frozen=True)
class RiskConfig:
    """Analytic risk of a range field (persistence, kalman, oracle)."""

    analytic_scale_m: float
    """Sigmoid scale around the encounter range, metres."""
    analytic_threshold: float
    """Risk at or above this is active."""


@dataclass(frozen=True)
class PerturbConfig:
    """Seeded command perturbations of the data-collection mode."""

    hold_s: float
    probability: float
    dvx_mps: float
    dvy_mps: float
    dwz_rps: float
    speed_relax: float


@dataclass(frozen=True)
class PlannerConfig:
    """Everything pipelines/planner.toml holds."""

    speed: SpeedConfig
    yaw: YawConfig
    rate_limits: RateLimits
    utility: UtilityWeights
    yielding: YieldingConfig
    memory: MemoryConfig
    validity: ValidityConfig
    risk: RiskConfig
    kalman: KalmanConfig
    perturb: PerturbConfig
    source: str = field(default="", metadata=spec(in_file=False))
    """The file it was read from (for messages and run metadata)."""
    command_limits: tuple[float, float] = field(default=(C.VX_MAX, C.VY_MAX),
                                                metadata=spec(in_file=False))
    """Forward and lateral command limits (m/s): the paper's 1.9 / 0.8, lowered by for_robot()
    to what the robot's locomotion can follow."""
    min_walk_mps: float = field(default=0.0, metadata=spec(in_file=False))
    """The smallest planar speed (m/s) the robot's locomotion walks at (0: any); set by
    for_robot(). The planner neither slides nor realigns slower, and counts a candidate slower
    than this as standing still (frtools.planner.planner.decide)."""

    def for_robot(self, max_command: tuple[float, float, float] | None, *,
                  min_walk_mps: float = 0.0) -> PlannerConfig:
        """This config with its command limits lowered to a robot's (vx, vy, wz) limits and the
        robot's smallest walking speed.

        A command the robot cannot follow is clipped inside the locomotion layer, where the
        planner's rate limits no longer see it: braking from a logged 1.9 m/s to a real 1.3 m/s
        would then start late. None (a robot without limits) keeps the paper's. A planar
        command slower than min_walk_mps leaves a legged robot standing (the go1 policy's), so a
        braking slide at that speed would not move it."""
        out = self if min_walk_mps == self.min_walk_mps else replace(
            self, min_walk_mps=float(min_walk_mps))
        if max_command is None:
            return out
        vx, vy, wz = (float(v) for v in max_command)
        return replace(out, command_limits=(min(self.command_limits[0], vx),
                                            min(self.command_limits[1], vy)),
                       yaw=replace(self.yaw, wz_max_rps=min(self.yaw.wz_max_rps, wz)))


PLANNER_WORDING = Wording(
    unknown="{source}: unknown section [{field}]", missing="{source}: missing section [{field}]",
    not_table="{source}: [{field}] must be a table",
    nested=Wording(unknown="{source}: unknown key {field}", missing="{source}: missing key {field}",
                   wrong="{source}: {field} must be a number, got {value}"))
"""Sections are [name], keys section.key: the words of the TOML file's own layout."""


def load_planner_config(path: str | Path | None = None) -> PlannerConfig:
    """Read and check a planner TOML file (default: pipelines/planner.toml).

    Raises ConfigError naming the file and the key on a missing, unknown or non-numeric key.
    """
    path = Path(path) if path is not None else DEFAULT_PATH
    data = read_toml(path, what="planner config")
    return coerce(PlannerConfig, data, source=str(path), wording=PLANNER_WORDING,
                  given={"source": str(path)})


def values_sha256(path: str | Path | None = None) -> str:
    """sha256 (hex) of a planner TOML file's values (default: pipelines/planner.toml): of its
    parsed tables as canonical JSON, so that comments and layout do not change it."""
    data = read_toml(Path(path) if path is not None else DEFAULT_PATH, what="planner config")
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


_DEFAULT: PlannerConfig | None = None


def default_config() -> PlannerConfig:
    """pipelines/planner.toml, read once per process."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_planner_config()
    return _DEFAULT
