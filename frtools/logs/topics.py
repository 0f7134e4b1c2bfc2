"""The log contract's topics (docs/format.md, section 4): one table that the writer, the reader's
contract check and `frtools inspect` all use."""

from __future__ import annotations

from dataclasses import dataclass

DEPTH = "/camera/depth/image_raw"
CAMERA_INFO = "/camera/depth/camera_info"
RANGES = "/frtools/ranges"
RANGES_GT = "/frtools/ranges_gt"
RANGES11_GT = "/frtools/ranges11_gt"
ODOM = "/odom"
TF = "/tf"
TF_STATIC = "/tf_static"
CMD_VEL = "/cmd_vel"
GOAL = "/goal_pose"
OBSTACLES = "/frtools/obstacles"
FORECAST = "/frtools/forecast"
PLANNER = "/frtools/planner"
CONTACT = "/frtools/contact"

META_RUN = "frtools.run"
META_OUTCOME = "frtools.outcome"
SCENE_ATTACHMENT = "scene.json"

FRAME_WORLD = "odom"
FRAME_BASE = "base_link"
FRAME_CAMERA = "camera_depth_optical_frame"


@dataclass(frozen=True)
class TopicSpec:
    """One row of the contract: a topic, its type, its nominal rate and who must have it."""

    topic: str
    typename: str
    rate_hz: float | None
    """Nominal rate; None for event or latched topics."""
    required: bool
    """Every log must have it."""
    sim_only: bool = False
    """Only simulation logs have it (privileged geometry)."""
    closed_loop_only: bool = False
    """Only planner-driven logs have it."""


CONTRACT: tuple[TopicSpec, ...] = (
    TopicSpec(DEPTH, "sensor_msgs/msg/Image", 20.0, required=False),
    TopicSpec(CAMERA_INFO, "sensor_msgs/msg/CameraInfo", 1.0, required=False),
    TopicSpec(RANGES, "sensor_msgs/msg/LaserScan", 20.0, required=True),
    TopicSpec(RANGES_GT, "sensor_msgs/msg/LaserScan", 20.0, required=False, sim_only=True),
    TopicSpec(RANGES11_GT, "sensor_msgs/msg/LaserScan", 20.0, required=False, sim_only=True),
    TopicSpec(ODOM, "nav_msgs/msg/Odometry", 50.0, required=True),
    TopicSpec(TF, "tf2_msgs/msg/TFMessage", 50.0, required=False),
    TopicSpec(TF_STATIC, "tf2_msgs/msg/TFMessage", None, required=False),
    TopicSpec(CMD_VEL, "geometry_msgs/msg/TwistStamped", 20.0, required=False),
    TopicSpec(GOAL, "geometry_msgs/msg/PoseStamped", 1.0, required=False),
    TopicSpec(OBSTACLES, "visualization_msgs/msg/MarkerArray", 20.0, required=False, sim_only=True),
    TopicSpec(FORECAST, "frtools_msgs/msg/RangeForecast", 20.0, required=False,
              closed_loop_only=True),
    TopicSpec(PLANNER, "frtools_msgs/msg/PlannerDecision", 20.0, required=False,
              closed_loop_only=True),
    TopicSpec(CONTACT, "frtools_msgs/msg/ContactEvent", None, required=False),
)

BY_TOPIC: dict[str, TopicSpec] = {spec.topic: spec for spec in CONTRACT}


def log_name(scene_id: str, controller: str, forecaster: str | None = None) -> str:
    """`<scene_id>__<controller>[-<forecaster>].mcap`, so several methods can share a folder."""
    method = controller if not forecaster else f"{controller}-{forecaster}"
    return f"{scene_id}__{method}.mcap"
