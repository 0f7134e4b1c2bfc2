"""Eq. ray-weight on a hand-made example, the soft minima, the trigger loss and the metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from frtools import constants as C
from frtools.features import encounter_label, trigger_label
from frtools.train.losses import (
    LossSettings,
    predictor_loss,
    ray_weights,
    regional_soft_minima,
    soft_min,
    trigger_loss,
)
from frtools.train.metrics import ForecastAccumulator, auroc, forecast_metrics, risk_threshold


def test_ray_weights_hand_made_example():
    # All targets 3 m and all predictions 2 m (underestimates), except four marked entries.
    target = torch.full((1, C.K, C.J), 3.0)
    pred = torch.full((1, C.K, C.J), 2.0)
    target[0, 0, 45] = 0.5          # step 1, center, near: 3 * 2 * 6 = 36 (underestimated)
    pred[0, 0, 45] = 0.4
    target[0, 5, 10] = 1.0          # step 6, side, close and overestimated: 1 * 1 * 1 * 3 = 3
    pred[0, 5, 10] = 1.1
    target[0, 1, 44] = 0.8          # step 2, center, near and overestimated: 3 * 2 * 6 * 3 = 108
    pred[0, 1, 44] = 0.9
    target[0, 9, 89] = 1.0          # step 10, side, close but underestimated: 1
    pred[0, 9, 89] = 0.9
    raw = torch.ones(C.K, C.J)
    raw[:3] *= 3.0
    raw[:, 40:50] *= 2.0
    raw[0, 45] = 36.0
    raw[5, 10] = 3.0
    raw[1, 44] = 108.0
    raw[9, 89] = 1.0
    # Unnormalised sum: 3 steps * (80 * 3 + 10 * 6) + 7 steps * (80 + 20) = 900 + 700 = 1600,
    # then the four marked entries replace 6, 1, 6 and 1 by 36, 3, 108 and 1.
    assert float(raw.sum()) == 1600 - 6 - 1 - 6 - 1 + 36 + 3 + 108 + 1
    w = ray_weights(pred, target)
    expected = raw / (1734.0 / 900.0)
    assert torch.allclose(w[0], expected, rtol=1e-6)
    assert float(w.mean()) == pytest.approx(1.0, rel=1e-6)
    assert float(w[0, 1, 44] / w[0, 9, 50]) == pytest.approx(108.0)


def test_ray_weights_normalise_over_the_whole_minibatch():
    target = torch.full((2, C.K, C.J), 3.0)
    target[1] = 0.5                     # the second sample is all near: 6x
    w = ray_weights(target - 0.1, target)
    assert float(w.mean()) == pytest.approx(1.0, rel=1e-6)
    assert torch.allclose(w[1] / w[0], torch.full((C.K, C.J), 6.0))


def test_soft_min_lies_between_min_and_mean_and_tracks_ties():
    x = torch.full((1, C.K, C.J), 6.0)
    x[0, 3, 20] = 1.0
    assert float(soft_min(x, 0.05)) == pytest.approx(1.0, abs=1e-6)
    x[0, 4, 21] = 1.0                   # a tie keeps the minimum (no log-count bias)
    assert float(soft_min(x, 0.05)) == pytest.approx(1.0, abs=1e-6)
    x[0, 5, 22] = 1.02                  # a near tie pulls it up a little
    value = float(soft_min(x, 0.05))
    assert 1.0 < value < 1.01
    regions = regional_soft_minima(x, 0.05)
    assert regions.shape == (1, 4)
    assert float(regions[0, 0]) == pytest.approx(value)     # full
    assert float(regions[0, 3]) == pytest.approx(value)     # right (bearings 0..39)
    assert float(regions[0, 1]) == pytest.approx(6.0)       # left
    assert float(regions[0, 2]) == pytest.approx(6.0)       # center


def test_trigger_loss_rewards_agreement_and_stays_finite():
    far = torch.tensor([[6.0, 6.0, 6.0, 6.0]])
    near = torch.tensor([[0.3, 6.0, 0.3, 6.0]])
    s = 0.05
    assert float(trigger_loss(far, torch.tensor([0.0]), smoothing=s)) < 1e-6
    assert float(trigger_loss(near, torch.tensor([1.0]), smoothing=s)) < 1e-4
    wrong = float(trigger_loss(far, torch.tensor([1.0]), smoothing=s))
    assert math.isfinite(wrong)
    assert wrong > 10.0
    # Center minimum exactly at the 0.8 m threshold: p = 1 - (1/2) (1 - sigmoid((0.538 - 0.8) / s)).
    edge = torch.tensor([[0.8, 6.0, 0.8, 6.0]])
    p = 1.0 - 0.5 * (1.0 - 1.0 / (1.0 + math.exp((0.8 - 0.538) / s)))
    assert float(trigger_loss(edge, torch.tensor([1.0]), smoothing=s)) == pytest.approx(
        -math.log(p), rel=1e-5)


def test_predictor_loss_terms_and_weights():
    torch.manual_seed(0)
    target = 0.5 + 5.0 * torch.rand(4, C.K, C.J)
    pred = (target + 0.2 * torch.randn_like(target)).requires_grad_()
    logit = torch.zeros(4, requires_grad=True)
    trig = torch.tensor([0.0, 1.0, 0.0, 1.0])
    enc = torch.tensor([1.0, 1.0, 0.0, 0.0])
    terms = predictor_loss(pred, logit, target=target, trigger=trig, encounter=enc,
                           settings=LossSettings())
    v = {k: float(t.detach()) for k, t in terms.items()}
    total = (v["losses/ray"] + 0.5 * v["losses/clr"] + 0.5 * v["losses/trig"]
             + 0.25 * v["losses/risk"])
    assert v["losses/total"] == pytest.approx(total, rel=1e-6)
    assert v["losses/risk"] == pytest.approx(math.log(2.0), rel=1e-6)
    given = predictor_loss(pred, logit, target=target, trigger=trig, encounter=enc,
                           settings=LossSettings(),
                           target_min=regional_soft_minima(target, 0.05))
    assert float(given["losses/total"].detach()) == pytest.approx(v["losses/total"], rel=1e-6)
    terms["losses/total"].backward()
    assert pred.grad is not None
    assert torch.isfinite(pred.grad).all()


def test_auroc_counts_ties_half():
    assert auroc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1], bool)) == 0.75
    assert auroc(np.array([0.5, 0.5]), np.array([0, 1], bool)) == 0.5
    assert math.isnan(auroc(np.array([0.5, 0.6]), np.array([1, 1], bool)))


def test_risk_threshold_limits_static_false_positives():
    # 200 static negatives with scores 0.000 .. 0.995: at most 1% (2 of them) may be flagged.
    neg = np.arange(200) / 200.0
    pos = np.array([0.99, 0.993, 0.996, 0.2])
    scores = np.concatenate([neg, pos])
    labels = np.concatenate([np.zeros(200, bool), np.ones(4, bool)])
    static = np.concatenate([np.ones(200, bool), np.zeros(4, bool)])
    thr, sens, fpr = risk_threshold(scores, labels, static, max_fp_rate=0.01)
    assert 0.985 < thr <= 0.99 + 1e-12       # just above the third-largest negative, 0.985
    assert fpr == pytest.approx(2 / 200)
    assert sens == pytest.approx(3 / 4)
    # Negatives of dynamic scenes do not count against the limit, however high they score.
    thr2, _, _ = risk_threshold(np.concatenate([scores, np.full(10, 0.999)]),
                                np.concatenate([labels, np.zeros(10, bool)]),
                                np.concatenate([static, np.zeros(10, bool)]), max_fp_rate=0.01)
    assert thr2 == thr


def test_forecast_accumulator_on_a_hand_made_batch():
    target = np.full((2, C.K, C.J), 3.0, np.float32)
    target[0, 4, 45] = 0.5                    # trigger (center minimum < 0.8)
    pred = target + 0.1
    pred[0, 4, 45] = 2.0                      # missed: center min predicted 2.0 vs 0.5
    acc = ForecastAccumulator()
    acc.update(pred=pred, target=target, trigger=np.array([True, False]),
               risk=np.array([0.9, 0.1], np.float32), encounter=np.array([True, False]),
               static=np.array([True, True]))
    out = acc.result(static_fp_rate=0.01)
    assert out["val/mae_all"] == pytest.approx((1799 * 0.1 + 1.5) / 1800, rel=1e-5)
    assert out["val/mae_first3"] == pytest.approx(0.1, rel=1e-5)
    assert out["val/mae_center_min"] == pytest.approx((1.5 + 0.1) / 2, rel=1e-5)
    assert out["val/trigger_sens"] == 0.0
    assert out["val/trigger_spec"] == 1.0
    assert out["val/risk_auroc"] == 1.0


def test_validation_figures_are_the_replay_figures_in_minibatches():
    # The trainer's val/* figures over two minibatches equal replay-eval's forecast figures of
    # the same forecasts in one piece (one implementation, whatever the batching).
    g = np.random.default_rng(3)
    target = g.uniform(0.3, 6.0, (7, C.K, C.J)).astype(np.float32)
    pred = np.clip(target + g.normal(0.0, 0.3, target.shape), 0.05, 6.0).astype(np.float32)
    risk = g.uniform(0.0, 1.0, 7).astype(np.float32)
    acc = ForecastAccumulator()
    for part in (slice(0, 3), slice(3, 7)):
        acc.update(pred=pred[part], target=target[part], trigger=trigger_label(target[part]),
                   risk=risk[part], encounter=encounter_label(target[part]),
                   static=np.ones(part.stop - part.start, bool))
    val = acc.result(static_fp_rate=0.01)
    replay = forecast_metrics(pred, risk, target, risk_threshold=val["val/risk_threshold"])
    assert 0.0 < val["val/mae_all"] < 1.0
    for key, name in (("val/mae_all", "mae_all_m"), ("val/mae_first3", "mae_first3_m"),
                      ("val/mae_center_min", "mae_center_min_m"),
                      ("val/trigger_sens", "trigger_sensitivity"),
                      ("val/trigger_spec", "trigger_specificity"),
                      ("val/risk_auroc", "risk_auroc"), ("val/risk_sens", "risk_sensitivity")):
        assert val[key] == replay[name] or (math.isnan(val[key]) and math.isnan(replay[name]))


def test_uniform_ray_weighting_is_the_plain_smooth_l1_mean():
    # "uniform" weighs every entry alike (the MAE's weighting): the ray term is the plain
    # smooth-L1 mean; eq. ray-weight puts the weight on overestimated near targets instead
    torch.manual_seed(1)
    target = 0.3 + 5.0 * torch.rand(3, C.K, C.J)
    pred = target + torch.where(target < 1.2, 0.3, 0.05)  # near entries overestimated most
    logit = torch.zeros(3)
    flags = dict(trigger=torch.zeros(3), encounter=torch.zeros(3))
    uniform = predictor_loss(pred, logit, target=target,
                             settings=LossSettings(ray_weighting="uniform"), **flags)
    paper = predictor_loss(pred, logit, target=target, settings=LossSettings(), **flags)
    plain = float(torch.nn.functional.smooth_l1_loss(pred, target, beta=0.1))
    assert float(uniform["losses/ray"]) == pytest.approx(plain, rel=1e-6)
    assert float(paper["losses/ray"]) > 2.0 * plain
    for key in ("losses/clr", "losses/trig", "losses/risk"):  # the other terms are the paper's
        assert float(uniform[key]) == pytest.approx(float(paper[key]), rel=1e-6)
