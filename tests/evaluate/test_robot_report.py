"""replay-eval on robot logs: no scene, no /frtools/ranges_gt, unknown outcome flags, bag times."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.errors import UsageError
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig

EPOCH_NS = 1_700_000_000_000_000_000
"""A bag's wall-clock start (2023-11-14), as an imported log's time_offset_ns carries."""
DURATION_S = 4.0
CLOSE_S = 2.0
"""The wall ahead starts closing in at this many seconds after the log's start."""


def _center_range(t: np.ndarray) -> np.ndarray:
    """6 m until CLOSE_S, then 1.5 m one horizon (0.5 s) later: the closing is largest there."""
    return np.clip(6.0 - 9.0 * np.clip(t - CLOSE_S, 0.0, None), 1.5, None)


def _robot_log(directory: Path, logs: Any, *, t0_ns: int, time_offset_ns: int | None,
               scene_id: str = "bag-0") -> Path:
    """One imported-style robot log: teleop, stratum robot, observed ranges only."""
    t = np.arange(round(DURATION_S / C.DT) + 1) * C.DT
    ranges = np.full((len(t), C.J), 6.0, dtype=np.float32)
    ranges[:, C.CENTER] = _center_range(t)[:, None]
    meta = {"split": "robot"} if time_offset_ns is None else {"time_offset_ns": time_offset_ns}
    return logs.write(directory, scene_id=scene_id, controller="teleop", forecaster=None,
                      stratum="robot", odom=logs.odom(duration_s=DURATION_S, vx=0.5),
                      ranges=ranges, t0_ns=t0_ns, extra_meta=meta,
                      outcome={"completed": None, "collided": None, "fell": None,
                               "timed_out": None, "t_end": DURATION_S,
                               "unknown": ["completed", "collided", "fell", "timed_out"]})


def _replay(inputs: Path, out: Path, **kw: Any) -> Any:
    kw = {"forecasters": ("persistence", "kalman"), "figures": False, **kw}
    return run_replay_eval(ReplayEvalConfig(inputs=(inputs,), out=out, bootstrap=200, **kw))


# The importer writes log times from 0 and keeps the bag time in time_offset_ns; another tool may
# write the bag's epoch times themselves, with or without the offset.
@pytest.mark.parametrize(("t0_ns", "time_offset_ns"), [(0, EPOCH_NS), (EPOCH_NS, None),
                                                        (EPOCH_NS, EPOCH_NS)],
                         ids=["importer", "epoch-times", "epoch-times-and-offset"])
def test_heatmap_caption_counts_seconds_from_the_log_start(
        tmp_path: Path, logs: Any, t0_ns: int, time_offset_ns: int | None) -> None:
    _robot_log(tmp_path / "runs", logs, t0_ns=t0_ns, time_offset_ns=time_offset_ns)
    out = tmp_path / "report"
    result = _replay(tmp_path / "runs", out)
    (tick,) = result.heatmaps
    # The center range closes the most over the horizon from CLOSE_S: that tick is shown.
    assert tick.t_s == pytest.approx(CLOSE_S)
    # The episode clock is the same one: vx after 2 s and the duration are those of the run.
    (episode,) = result.episodes
    assert episode.duration_s == pytest.approx(DURATION_S)
    assert episode.vx_mps == pytest.approx(0.5)


def test_robot_logs_give_a_report_without_numpy_warnings(tmp_path: Path, logs: Any) -> None:
    """No completion is known (NaN in every method's mean): figures and tables say so quietly."""
    _robot_log(tmp_path / "runs", logs, t0_ns=0, time_offset_ns=EPOCH_NS)
    out = tmp_path / "report"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = _replay(tmp_path / "runs", out, forecasters=("persistence",), figures=True)
    (summary,) = result.summaries
    assert np.isnan(summary.means["all"]["completion"])
    assert (out / "fig5a_completion_speed.png").stat().st_size > 0
    # The heatmap caption counts seconds from the log's start, not from the bag's epoch.
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["figures"]["fig3a_heatmap_0.png"]["t_s"] == pytest.approx(CLOSE_S)
    report = (out / "report.md").read_text()
    assert re.findall(r"at t = (-?[\d.]+) s", report) == ["2.00"]
    assert "Pareto frontier (both axes maximised; privileged methods excluded): none (" in report


def test_default_reference_is_silent_and_a_missing_one_is_a_usage_error(
        tmp_path: Path, logs: Any, capsys: pytest.CaptureFixture[str]) -> None:
    runs = tmp_path / "runs"
    _robot_log(runs, logs, t0_ns=0, time_offset_ns=EPOCH_NS)
    result = _replay(runs, tmp_path / "r1", forecast_replay=False)
    assert result.reference is None  # one method: nothing to take differences against
    assert not [n for n in result.notes if "reference" in n]
    # Asked for by name, a method the logs do not have is an error naming the option and choices.
    with pytest.raises(UsageError, match=r"--reference futureray: no such method in the logs "
                                         r"\(methods: teleop\)"):
        _replay(runs, tmp_path / "r2", forecast_replay=False, reference="futureray")
    assert not (tmp_path / "r2").exists()
    code = main(["replay-eval", str(runs), "--out", str(tmp_path / "r3"), "--no-replay",
                 "--bootstrap", "200"])
    captured = capsys.readouterr()
    assert code == 0
    assert "note: --reference" not in captured.out + captured.err
    code = main(["replay-eval", str(runs), "--out", str(tmp_path / "r4"), "--no-replay",
                 "--reference", "kalman"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--reference kalman: no such method in the logs (methods: teleop)" in err
