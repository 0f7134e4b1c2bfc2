"""Checks of a build's splits: train and val share no log, and no split comes out empty.

Scene-disjointness of different files is checked as the logs are read (frtools.dataset.build);
these checks catch the two ways a build goes wrong before or after that: the same files given
to both splits, and a split that no log filled.
"""

from __future__ import annotations

from pathlib import Path

from frtools import constants as C
from frtools.dataset.manifest import SUPERSEDED, Manifest
from frtools.dataset.options import BuildOptions
from frtools.errors import DatasetError, UsageError


def check_shared_logs(options: BuildOptions, found: list[tuple[str, Path]]) -> None:
    """UsageError when the train and val folders hold the same log files (the same folder, or
    one inside the other): splits must be scene-disjoint."""
    seen: dict[Path, str] = {}
    shared: list[Path] = []
    for split, path in found:
        key = path.resolve()
        if seen.setdefault(key, split) != split:
            shared.append(path)
    if shared:
        raise UsageError(f"--train {options.train} and --val {options.val}: the train and val "
                         f"splits share {len(shared)} log(s) (e.g. {shared[0]}); splits must be "
                         "scene-disjoint: give --val a folder of other scenes' logs, or split one "
                         "pool with --val-fraction")


def check_filled(options: BuildOptions, manifest: Manifest) -> None:
    """DatasetError naming the split, and what would fill it, when train (or a val that was
    asked for with --val or --val-fraction) got no rows: no samples, nor perception frames."""
    wanted = ["train"] + (["val"] if options.val is not None or options.val_fraction is not None
                          else [])
    for name in wanted:
        summary = manifest.splits[name]
        if summary.labels.samples or summary.perception_frames:
            continue  # a --perception build may fill a split with depth frames only
        head = f"{name} split is empty (0 samples{', 0 perception frames' * options.perception})"
        read = [r for r in manifest.logs if r.split == name]
        if read:
            reasons: dict[str, int] = {}
            for record in read:
                for key, n in record.samples.skipped.items():
                    reasons[key] = reasons.get(key, 0) + n
            top = ", ".join(f"{k} {n}" for k, n in
                            sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))[:3])
            need = C.HISTORY + C.K
            raise DatasetError(
                f"{head}: its {len(read)} log(s) gave no sample (anchors skipped: "
                f"{top or 'none'}); a sample needs {need} consecutive clean frames "
                f"({(need - 1) * C.DT:g} s) of ranges and odometry: add more or longer logs (for "
                "imported bags, a longer --episode-s of `frtools record --from-bag`)")
        if options.val_fraction is not None and manifest.logs:
            scenes = {s: len({r.scene_id for r in manifest.logs if r.split == s})
                      for s in ("train", "val")}
            raise DatasetError(
                f"{head}: --val-fraction {options.val_fraction} split the {sum(scenes.values())} "
                f"scene(s) into {scenes['train']} for train and {scenes['val']} for val, and a "
                "stratum needs two or more scenes to give both splits one: add logs of more "
                "scenes (for imported bags, a lower --episode-s of `frtools record --from-bag` "
                "cuts each bag into more episodes), change --val-fraction, or give --val a "
                "folder of validation logs")
        left_out = [s for s in manifest.skipped_logs if s.split == name
                    and s.reason != SUPERSEDED]
        if left_out:
            raise DatasetError(f"{head}: every one of its logs was skipped (--skip-bad); the "
                               f"first: {left_out[0].reason}")
        how = (f" (--val-fraction {options.val_fraction} gave every scene to val)"
               if options.val_fraction is not None and name == "train" else "")
        raise DatasetError(f"{head}: no log went to it{how}")

__all__ = ["check_filled", "check_shared_logs"]
