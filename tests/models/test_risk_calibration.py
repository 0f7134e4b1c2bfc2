"""The learned risk's calibration into the analytic risk's units: the fit, what the checkpoint and
its ONNX export carry, and what the FutureRay forecaster hands the planner."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.errors import ModelError
from frtools.train.metrics import risk_calibration

torch = pytest.importorskip("torch")

SCALE = 0.15


def analytic(low_m: float) -> float:
    return 1.0 / (1.0 + math.exp(-(C.ENCOUNTER_RANGE - low_m) / SCALE))


def test_the_fit_is_the_mean_analytic_risk_per_score_with_violators_pooled() -> None:
    # score 0.1: nothing near (risk ~0); 0.5: two returns at 0.3 m and two at the encounter
    # range (mean 0.75); 0.9: four at the encounter range (0.5). 0.5 > 0.9 violates the order,
    # so the two pool: (2 x ~1 + 6 x 0.5) / 8.
    scores = np.array([0.1] * 4 + [0.5] * 4 + [0.9] * 4)
    low = np.array([6.0] * 4 + [0.3, 0.3, C.ENCOUNTER_RANGE, C.ENCOUNTER_RANGE]
                   + [C.ENCOUNTER_RANGE] * 4)
    xs, ys = risk_calibration(scores[::-1], low[::-1], scale_m=SCALE)  # order does not matter
    np.testing.assert_allclose(xs, [0.0, 0.1, 0.5, 0.9, 1.0])  # the ends 0 and 1 added
    pooled = (2 * analytic(0.3) + 6 * 0.5) / 8
    fit = np.array([analytic(6.0), analytic(6.0), pooled, pooled, pooled])
    # squeezed by four 1e-6 steps, one step added per knot: strictly increasing within [0, 1]
    np.testing.assert_allclose(ys, fit * (1 - 4e-6) + 1e-6 * np.arange(5), atol=1e-12)
    assert pooled == pytest.approx(0.625, abs=1e-3)
    assert np.all(np.diff(ys) > 0)


def test_the_table_stays_strictly_increasing_within_0_1_at_the_ends() -> None:
    # one distinct score: still a table the loader takes (0, s, 1)
    xs, ys = risk_calibration(np.full(5, 0.3), np.full(5, 0.2), scale_m=SCALE)
    np.testing.assert_allclose(xs, [0.0, 0.3, 1.0])
    assert np.all(np.diff(ys) > 0)
    # every sample touching: the fit is within 3e-11 of 1, and no knot goes flat at 1
    scores = np.linspace(0.0, 1.0, 200)
    xs, ys = risk_calibration(scores, np.full(200, -2.0), scale_m=SCALE, knots=64)
    assert len(xs) == 64
    assert np.all(np.diff(ys) > 0)
    assert ys[-1] <= 1.0
    assert ys[0] >= 0.0


def test_knots_are_capped_spread_by_count_and_keep_both_ends() -> None:
    g = np.random.default_rng(0)
    scores = g.random(5000) ** 3                       # most samples at low scores
    low = C.ENCOUNTER_RANGE - 0.6 * (scores - 0.5) + 0.05 * g.standard_normal(5000)
    xs, ys = risk_calibration(scores, low, scale_m=SCALE, knots=16)
    assert 2 < len(xs) <= 16 + 2
    assert (xs[0], xs[1]) == (0.0, scores.min())
    assert (xs[-2], xs[-1]) == (scores.max(), 1.0)
    assert np.all(np.diff(xs) > 0)
    assert np.all(np.diff(ys) > 0)
    # spread by count: as many samples between neighbouring knots, not as much score
    between = np.histogram(scores, bins=xs[1:-1])[0]
    assert between.max() < 3 * between.min()
    # the mean analytic risk of the samples near a score, within the noise
    mid = (scores > 0.2) & (scores < 0.3)
    target = 1 / (1 + np.exp(-(C.ENCOUNTER_RANGE - low[mid]) / SCALE))
    assert np.interp(0.25, xs, ys) == pytest.approx(target.mean(), abs=0.05)
    assert risk_calibration(np.zeros(0), np.zeros(0), scale_m=SCALE)[1].tolist() == [0.0, 1.0]


def tiny_model() -> tuple[object, object]:
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig

    torch.manual_seed(0)
    cfg = PredictorConfig(frame_hidden=16, frame_embed=8, gru_hidden=8, context_hidden=16,
                          range_hidden=16, risk_hidden=8)
    return FutureRayPredictor(cfg).eval(), cfg


def save(path: Path, model: object, cfg: object, **extra: object) -> Path:
    from frtools.models.checkpoint import FORMAT, save_checkpoint

    return save_checkpoint(path, {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION,
        "model": model.state_dict(),  # type: ignore[attr-defined]
        "model_config": cfg.to_dict(), "config": {},  # type: ignore[attr-defined]
        "risk_threshold": 0.5, **extra})


KNOTS = {"score": [0.0, 0.5, 1.0], "risk": [0.0, 0.2, 0.9], "scale_m": SCALE}


def test_the_forecaster_plans_on_the_calibrated_risk_from_checkpoint_and_onnx(
        tmp_path: Path) -> None:
    from frtools.models.checkpoint import load_predictor
    from frtools.planner.forecasters import make_forecaster
    from frtools.train.export import export_onnx

    model, cfg = tiny_model()
    pt = save(tmp_path / "best.pt", model, cfg, risk_calibration=KNOTS)
    onnx = export_onnx(model, tmp_path / "best.onnx", opset=17,  # type: ignore[arg-type]
                       metadata={"schema_version": C.SCHEMA_VERSION, "risk_threshold": 0.5,
                                 "risk_calibration": KNOTS, "model_config": cfg.to_dict()})
    g = np.random.default_rng(1)
    h = (0.5 + 3 * g.random((4, C.HISTORY, C.J))).astype(np.float32)
    ctx = np.zeros((4, C.CONTEXT_DIM), np.float32)
    cur = h[:, -1]
    for path in (pt, onnx):
        raw = load_predictor(path).predict(h, ctx)[1]
        fr = make_forecaster("futureray", model_path=path)
        assert fr.risk_threshold == pytest.approx(0.2)  # the training threshold 0.5, mapped
        _, risk = fr.forecast(h, ctx, cur)
        np.testing.assert_allclose(risk, np.interp(raw, KNOTS["score"], KNOTS["risk"]),
                                   atol=1e-6)
        assert not np.allclose(risk, raw, atol=1e-3)
    # a model trained before the calibration: its probability as it is
    old = save(tmp_path / "old.pt", model, cfg)
    fr = make_forecaster("futureray", model_path=old)
    assert fr.risk_threshold == pytest.approx(0.5)
    np.testing.assert_allclose(fr.forecast(h, ctx, cur)[1], load_predictor(old).predict(h, ctx)[1],
                               atol=1e-6)


def test_every_score_keeps_its_side_of_the_training_threshold(tmp_path: Path) -> None:
    from frtools.models.checkpoint import load_predictor

    model, cfg = tiny_model()
    # the trainer's threshold lies one float64 step above the static negative that sets it
    negative = np.float32(0.9)
    threshold = float(np.nextafter(np.float64(negative), np.inf))
    flat = {"score": [0.0, 1.0], "risk": [0.0, 1.0 - 1e-6]}  # slope < 1: the two would round equal
    loaded = load_predictor(save(tmp_path / "a.pt", model, cfg, risk_calibration=flat,
                                 risk_threshold=threshold))
    at = np.float32(loaded.level_threshold)
    above = np.nextafter(negative, np.float32(1.0))
    levels = loaded.calibrated(np.array([negative, above, 0.2, 1.0], dtype=np.float32))
    assert levels.dtype == np.float32
    assert levels[0] < at  # the negative stays below: raw False, calibrated False
    assert levels[1] >= at
    assert levels[2] < at
    assert levels[3] >= at
    # a threshold above every score (more than the allowed share of static negatives at 1.0)
    # stays out of reach, though the table clamps everything above its last knot
    top = load_predictor(save(tmp_path / "b.pt", model, cfg, risk_calibration=flat,
                              risk_threshold=float(np.nextafter(1.0, 2.0))))
    assert np.all(top.calibrated(np.array([1.0, 0.99], dtype=np.float32))
                  < np.float32(top.level_threshold))


@pytest.mark.parametrize("bad", [
    {"score": [0.0, 1.0]},                                  # no risks
    {"score": [0.0, 0.5, 0.4], "risk": [0.0, 0.1, 0.2]},   # scores not increasing
    {"score": [0.0, 1.0], "risk": [0.5, 0.2]},             # risks falling
    {"score": [0.0], "risk": [0.0]},                        # one knot
    {"score": [0.0, float("nan")], "risk": [0.0, 0.5]},    # not a number
    {"score": [0.0, 1.0], "risk": [0.0, 7.0]},             # a risk above 1
    "0.5",
])
def test_a_malformed_calibration_fails_naming_the_file(tmp_path: Path, bad: object) -> None:
    from frtools.models.checkpoint import load_predictor

    model, cfg = tiny_model()
    path = save(tmp_path / "best.pt", model, cfg, risk_calibration=bad)
    with pytest.raises(ModelError, match=r"best\.pt: risk_calibration"):
        load_predictor(path)


def test_a_malformed_calibration_in_the_onnx_metadata_fails_naming_the_file(
        tmp_path: Path) -> None:
    from frtools.models.checkpoint import load_predictor
    from frtools.train.export import export_onnx

    model, cfg = tiny_model()
    path = export_onnx(model, tmp_path / "best.onnx", opset=17,  # type: ignore[arg-type]
                       metadata={"schema_version": C.SCHEMA_VERSION,
                                 "risk_calibration": "{not json", "model_config": cfg.to_dict()})
    with pytest.raises(ModelError, match=r"best\.onnx: risk_calibration is not a score"):
        load_predictor(path)


def test_a_calibration_in_other_analytic_units_than_the_planners_is_refused(
        tmp_path: Path) -> None:
    from frtools.planner.config import default_config
    from frtools.planner.forecasters import make_forecaster

    model, cfg = tiny_model()
    ours = default_config().risk.analytic_scale_m
    path = save(tmp_path / "best.pt", model, cfg, risk_calibration={**KNOTS, "scale_m": 2 * ours})
    with pytest.raises(ModelError, match=r"best\.pt: its risk calibration .* analytic_scale_m"):
        make_forecaster("futureray", model_path=path)
    same = save(tmp_path / "same.pt", model, cfg, risk_calibration={**KNOTS, "scale_m": ours})
    assert make_forecaster("futureray", model_path=same).risk_threshold == pytest.approx(0.2)
