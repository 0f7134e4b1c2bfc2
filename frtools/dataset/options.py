"""The options of a build-dataset run (frtools.dataset.build), their checks and the part of
them recorded in dataset.json; the split checks (frtools.dataset.splits) read them too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from frtools import constants as C
from frtools.errors import UsageError
from frtools.executor import ExecutorSpec
from frtools.paths import check_out_dir


@dataclass(frozen=True)
class BuildOptions:
    """Everything a build depends on (all but where it runs are recorded in the manifest)."""

    out: Path
    """The dataset folder to create (replaced if it already holds a dataset)."""
    train: Path
    """Folder of training logs, or the single pool split by `val_fraction`."""
    val: Path | None = None
    """Folder of validation logs (scene-disjoint from `train`)."""
    val_fraction: float | None = None
    """Split the `train` pool instead: this fraction of each stratum's scenes go to val."""
    samples_per_log: int | None = None
    """Anchors (and perception frames) drawn per log without replacement; None = all."""
    perception: bool = False
    """Also write perception/{train,val} (depth frames with 11- and 90-ray targets)."""
    seed: int = 0
    """Seeds the per-log draws (frtools.seeding)."""
    tolerance_ms: float = 10.0
    """A message matches a frame time within this many milliseconds."""
    skip_bad: bool = False
    """Skip (and count) logs with a missing topic, wrong type or bad metadata instead of failing."""
    workers: int = 1
    """Worker processes (or Ray CPUs); the output does not depend on it."""
    executor: str = "local"
    """'local' or 'ray' (frtools.executor); the output does not depend on it."""
    ray_address: str | None = None
    """With executor 'ray': the cluster to connect to; None starts Ray on this machine."""

    def validate(self) -> None:
        """UsageError for options that cannot be combined or are out of range."""
        if self.val is not None and self.val_fraction is not None:
            raise UsageError("--val and --val-fraction exclude each other")
        if self.val_fraction is not None and not 0.0 < self.val_fraction < 1.0:
            raise UsageError(f"--val-fraction {self.val_fraction}: must be in (0, 1)")
        if self.samples_per_log is not None and self.samples_per_log < 1:
            raise UsageError(f"--samples-per-log {self.samples_per_log}: must be at least 1")
        if not 0.0 < self.tolerance_ms < C.DT * 1000 / 2:
            raise UsageError(f"--tolerance-ms {self.tolerance_ms}: must be in (0, "
                             f"{C.DT * 1000 / 2:g}) so that frames 50 ms apart stay distinct")
        self.executor_spec.validate()
        for name, folder in (("--train", self.train), ("--val", self.val)):
            if folder is not None and not folder.is_dir():
                raise UsageError(f"{name} {folder}: not a folder")
        check_out_dir(self.out)

    @property
    def executor_spec(self) -> ExecutorSpec:
        """Where the logs are read."""
        return ExecutorSpec(kind=self.executor, workers=self.workers,
                            ray_address=self.ray_address)

    @property
    def tolerance_ns(self) -> int:
        return round(self.tolerance_ms * 1e6)

    def recorded(self) -> dict[str, Any]:
        """The options as written into dataset.json (paths as given; not where it ran)."""
        out = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}
        for key in ("workers", "executor", "ray_address"):
            out.pop(key)
        return out


__all__ = ["BuildOptions"]
