"""One exception hierarchy. The CLI maps each to a one-line message and an exit code."""

from __future__ import annotations


class FrtoolsError(Exception):
    """Root of every error frtools raises on purpose. Its message is shown to the user as is."""

    exit_code = 1


class UsageError(FrtoolsError):
    """A command-line argument or option that cannot be used."""

    exit_code = 2


class ConfigError(FrtoolsError):
    """A config file (TOML) that does not parse or names an unknown field."""

    exit_code = 2


class SceneError(FrtoolsError):
    """An unknown cohort, split or family, or a scene index out of range."""

    exit_code = 2


class SimError(FrtoolsError):
    """The simulator could not build or run a scene."""


class LogError(FrtoolsError):
    """A log file that cannot be read, or breaks the log contract (docs/format.md, section 4)."""


class DatasetError(FrtoolsError):
    """A dataset folder or table that cannot be built or read."""


class TrainError(FrtoolsError):
    """Training could not start or continue (bad dataset, bad checkpoint)."""


class ModelError(FrtoolsError):
    """A checkpoint or ONNX file that cannot be loaded."""


class BagError(FrtoolsError):
    """A ROS bag that cannot be imported."""


class EvalError(FrtoolsError):
    """replay-eval could not compute its figures from the given logs."""


__all__ = [
    "BagError",
    "ConfigError",
    "DatasetError",
    "EvalError",
    "FrtoolsError",
    "LogError",
    "ModelError",
    "SceneError",
    "SimError",
    "TrainError",
    "UsageError",
]
