"""Imported robot logs feed build-dataset: observed labels equal the later observed fields."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from frtools import constants as C
from frtools.dataset.build import build_dataset
from frtools.dataset.io import read_split
from frtools.dataset.options import BuildOptions
from frtools.dataset.schema import as_numpy
from frtools.logs import read_log, topics
from frtools.logs.reader import decode_scans
from frtools.robot.importer import ImportConfig, import_bags


def test_imported_logs_give_observed_samples(tmp_path: Path, synth: Any) -> None:
    runs = tmp_path / "runs"
    bag = synth.wall_depth_bag(tmp_path / "approach", "mcap", synth.WallRun(duration_s=2.0))
    m = synth.write_map(tmp_path / "map.toml", synth.DEPTH_MAP.format(twist="child"))
    [entry] = import_bags(ImportConfig(bags=(bag,), map_path=m, out_dir=runs)).logs
    manifest = build_dataset(BuildOptions(out=tmp_path / "ds", train=runs))
    assert manifest is not None
    table = read_split(tmp_path / "ds", "train")
    # 41 frames at 20 Hz: anchors need 4 earlier and 10 later frames -> 27 samples.
    assert table.num_rows == 41 - (C.HISTORY - 1) - C.K
    assert set(table.column("label_source").to_pylist()) == {"observed"}
    assert set(table.column("stratum").to_pylist()) == {"robot"}
    assert set(table.column("scene_id").to_pylist()) == {"approach"}
    log = read_log(runs / entry["log"], topics_wanted=[topics.RANGES])
    t, observed = decode_scans(log.messages[topics.RANGES])
    row_of = {int(v): i for i, v in enumerate(t)}
    anchors = np.asarray(table.column("t_ns").to_pylist())
    future = as_numpy(table, "future").reshape(-1, C.K, C.J)
    history = as_numpy(table, "history").reshape(-1, C.HISTORY, C.J)
    for n, anchor in enumerate(anchors):
        i = row_of[int(anchor)]
        np.testing.assert_array_equal(future[n], observed[i + 1: i + 1 + C.K])
        np.testing.assert_array_equal(history[n], observed[i - C.HISTORY + 1: i + 1])
    # The wall approaches at 0.5 m/s: the robot closes in, so the context sees it.
    context = as_numpy(table, "context").reshape(-1, C.CONTEXT_DIM)
    np.testing.assert_allclose(context[:, 0], 0.5, atol=1e-6)
    np.testing.assert_allclose(context[:, 1], 0.2, atol=1e-6)
