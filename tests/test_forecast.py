"""Forecaster: shapes, Eq. (1)-(3), ground-truth forecasts, safe save/load, short training."""

import numpy as np
import pytest
import torch

from cobev.classes import BevClass
from cobev.forecast import (
    Forecast,
    ForecastConfig,
    ForecastNet,
    forecast,
    ground_truth_forecast,
    load_forecaster,
    save_forecaster,
    semantic_masks,
)
from cobev.forecast.dataset import ForecastSamples, split_held_out, toy_samples
from cobev.forecast.metrics import SegMetrics, confusion
from cobev.forecast.train import FitConfig, class_weights, fit

SMALL = ForecastConfig(input_frames=(-4, -2, 0), horizon=3, grid=(32, 32), channels=(8, 16, 16))


def test_forecast_shapes_and_softmax():
    torch.manual_seed(0)
    model = ForecastNet(SMALL)
    obs = np.random.default_rng(0).integers(0, 4, (3, 32, 32), dtype=np.uint8)
    fc = forecast(model, obs)
    assert fc.P.shape == (3, 4, 32, 32) and fc.P.dtype == np.float32
    assert fc.M.shape == (3, 32, 32) and fc.M.dtype == np.uint8
    np.testing.assert_allclose(fc.P.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(fc.M, np.argmax(fc.P, axis=1))  # Eq. 3
    batch = forecast(model, np.stack([obs, obs]))
    assert len(batch) == 2 and np.allclose(batch[1].P, fc.P, atol=1e-5)
    # A 30-frame window is subsampled to the configured inputs.
    window = np.zeros((30, 32, 32), np.uint8)
    window[[25, 27, 29]] = obs
    np.testing.assert_allclose(forecast(model, window).P, fc.P, atol=1e-6)


def test_semantic_masks_ties_go_to_lower_class():
    P = np.zeros((1, 4, 1, 2), np.float32)
    P[0, :, 0, 0] = [0.1, 0.4, 0.4, 0.1]
    P[0, :, 0, 1] = [0.0, 0.0, 0.2, 0.8]
    np.testing.assert_array_equal(semantic_masks(P), [[[1, 3]]])


def test_ground_truth_forecast_is_one_hot():
    fut = np.array([[[0, 1], [2, 3]]], np.uint8)
    fc = ground_truth_forecast(fut)
    assert fc.P[0, BevClass.OCCUPIED, 0, 1] == 1.0 and fc.P[0, :, 0, 1].sum() == 1.0
    np.testing.assert_array_equal(fc.M, fut)
    with pytest.raises(ValueError):
        Forecast(np.zeros((2, 3, 4, 4), np.float32))


def test_config_validation():
    with pytest.raises(ValueError):
        ForecastConfig(input_frames=(-5, -10, 0))
    with pytest.raises(ValueError):
        ForecastConfig(input_frames=(-5, -1))  # must end at t = 0
    with pytest.raises(ValueError):
        ForecastConfig(grid=(100, 100))
    assert ForecastConfig.from_dict(SMALL.to_dict()) == SMALL


def test_save_load_round_trip_weights_only(tmp_path):
    torch.manual_seed(1)
    model = ForecastNet(SMALL)
    path = save_forecaster(tmp_path / "f.pt", model, metadata={"note": "test", "epochs": 1})
    payload = torch.load(path, weights_only=True)  # plain containers only
    assert payload["config"]["grid"] == [32, 32]
    loaded, cfg = load_forecaster(path)
    assert cfg == SMALL
    obs = np.random.default_rng(2).integers(0, 4, (3, 32, 32), dtype=np.uint8)
    np.testing.assert_allclose(forecast(loaded, obs).P, forecast(model, obs).P, atol=1e-6)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        load_forecaster(tmp_path / "bad.pt")


def test_metrics_hand_worked():
    pred = np.array([0, 0, 1, 1, 2])
    true = np.array([0, 1, 1, 1, 3])
    m = SegMetrics.from_confusion(confusion(pred, true))
    assert m.pixel_accuracy == pytest.approx(3 / 5)
    # IoU: empty 1/(1+2-1)=0.5, occupied 2/(3+2-2)=2/3, shadow 0/(0+1-0)=0, oor 0.
    np.testing.assert_allclose(m.iou, [0.5, 2 / 3, 0.0, 0.0])
    # Recall over present true classes: empty 1, occupied 2/3, oor 0.
    assert m.mean_class_accuracy == pytest.approx((1 + 2 / 3 + 0) / 3)


def test_class_weights_favour_rare_classes():
    y = np.array([0] * 90 + [1] * 10, np.uint8)
    w = class_weights(y, power=0.5)
    assert w[1] > w[0] and w[2] == 0 and np.isclose(w[:2].mean(), 1.0)


def test_split_has_no_overlapping_windows():
    source = np.repeat([0, 1], 100)
    frame0 = np.tile(np.arange(100) * 10, 2)
    tr, va = split_held_out(source, frame0, 0.25, seed=0, block_frames=200)
    assert len(tr) and len(va) and not set(tr) & set(va)
    for s in (0, 1):
        a = frame0[tr][source[tr] == s]
        b = frame0[va][source[va] == s]
        if len(a) and len(b):
            assert np.abs(a[:, None] - b[None]).min() >= 40


def test_samples_npz_round_trip(tmp_path):
    s = toy_samples(3, SMALL, seed=0)
    s2 = ForecastSamples.load(s.save(tmp_path / "s.npz"))
    np.testing.assert_array_equal(s.x, s2.x)
    np.testing.assert_array_equal(s.y, s2.y)
    assert {BevClass.OCCUPIED, BevClass.SHADOW, BevClass.OUT_OF_RANGE} <= set(np.unique(s.y))


def test_short_training_run_lowers_the_loss(tmp_path):
    train_set = toy_samples(24, SMALL, seed=0)
    val_set = toy_samples(8, SMALL, seed=1)
    res = fit(train_set, val_set, SMALL, FitConfig(epochs=4, batch_size=4, lr=1e-2, progress=False),
              checkpoint_dir=tmp_path)
    losses = [h["train_loss"] for h in res.history]
    assert losses[-1] < 0.8 * losses[0]
    assert res.history[-1]["pixel_accuracy"] > res.history[0]["pixel_accuracy"]
    assert (tmp_path / "checkpoint.pt").is_file()
    assert set(res.metrics) >= {"iou_occupied", "pixel_accuracy", "mean_class_accuracy"}


def test_lr_schedule_follows_the_time_limit():
    from cobev.forecast.train import lr_factor

    assert lr_factor(0, 100) == pytest.approx(1.0)
    assert lr_factor(100, 100) == pytest.approx(0.05)
    assert lr_factor(50, 100) == pytest.approx(0.525)
    # Half the steps but the whole time limit spent: already at the floor.
    assert lr_factor(50, 100, elapsed_s=10.0, time_limit_s=10.0) == pytest.approx(0.05)
    assert lr_factor(10, 100, elapsed_s=5.0, time_limit_s=10.0) == pytest.approx(0.525)
    assert lr_factor(60, 100, elapsed_s=1.0, time_limit_s=10.0) == pytest.approx(lr_factor(60, 100))


def test_persistence_baselines():
    from cobev.forecast.heldout import baseline_prediction, confusions, report

    x = np.array([[[[0, 1], [2, 3]]]], dtype=np.uint8)  # (1, 1, 2, 2)
    p = baseline_prediction("persist", x, 2)
    assert p.shape == (1, 2, 2, 2) and (p == x[:, -1:]).all()
    q = baseline_prediction("persist_static", x, 2)
    assert q[0, 0].tolist() == [[0, 0], [2, 3]]
    s = ForecastSamples(x, np.repeat(x, 2, axis=1), np.zeros(1, np.int64), np.zeros(1, np.int64))
    r = report(confusions(None, s))
    assert r["persist"]["all_steps"]["pixel_accuracy"] == 1.0
    assert r["persist_static"]["all_steps"]["pixel_accuracy"] == 0.75
    with pytest.raises(KeyError):
        baseline_prediction("nope", x, 1)


def test_gt_vision_share_draws_shadow_free_samples(hidden_pedestrian):
    from cobev.config import SimConfig
    from cobev.forecast.dataset import scenario_samples
    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = hidden_pedestrian()
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    cfg = ForecastConfig()
    occluded = scenario_samples(rec, [sc], cfg, SimConfig(), 0)
    clear = scenario_samples(rec, [sc], cfg, SimConfig(), 0, gt_vision_share=1.0)
    n = 1 + len(sc.comm)
    assert len(occluded) == len(clear) == n
    # The truck casts shadow in every occluded sample; with ground-truth vision there is none.
    assert all((x == BevClass.SHADOW).any() for x in occluded.x)
    assert not (clear.x == BevClass.SHADOW).any() and not (clear.y == BevClass.SHADOW).any()
    # The hidden pedestrian is OCCUPIED in the ego's clear input but not in its occluded one.
    assert (clear.x[0] == BevClass.OCCUPIED).sum() > (occluded.x[0] == BevClass.OCCUPIED).sum()


@pytest.mark.parametrize("prior", ["none", "ctrv"])
def test_fast_forward_equals_the_plain_network(prior):
    """The lookups and the upsample-then-head order compute exactly the plain definition: 1x1
    skip convs of the last frame's one-hot (and of the prior's at each step), head, upsample."""
    import torch.nn.functional as F

    from cobev.forecast.model import one_hot_inputs

    torch.manual_seed(0)
    cfg = ForecastConfig(input_frames=(-4, -2, 0), horizon=3, grid=(32, 32), channels=(8, 16, 16),
                         prior=prior)
    net = ForecastNet(cfg).eval()
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.3 * torch.randn_like(p))  # break the identity init of the prior skip
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.integers(0, 4, (2, 3, 32, 32), dtype=np.uint8))
    pr = torch.from_numpy(rng.integers(0, 4, (2, 3, 32, 32), dtype=np.uint8)) if prior != "none" else None
    with torch.inference_mode():
        got = net(x, pr)
        frames = x if pr is None else torch.cat([x, pr], 1)
        e1 = net.enc1(one_hot_inputs(frames))
        e2 = net.enc2(e1)
        e3 = net.enc3(e2)
        up = lambda a, b: F.interpolate(a, size=b.shape[-2:], mode="bilinear", align_corners=False)  # noqa: E731
        d2 = net.dec2(torch.cat([up(e3, e2), e2], 1))
        d1 = net.dec1(torch.cat([up(d2, e1), e1], 1))
        want = up(net.head(d1), x) + net.skip(one_hot_inputs(x[:, -1:]))
        want = want.view(2, 3, 4, 32, 32)
        if pr is not None:
            steps = one_hot_inputs(pr).view(2 * 3, 4, 32, 32)
            want = want + net.prior_skip(steps).view(2, 3, 4, 32, 32)
    torch.testing.assert_close(got, want, atol=1e-4, rtol=1e-4)  # float32 rounding only


def test_inference_forward_equals_the_autograd_path():
    """Inference adds the skip rows in place (``ForecastNet.forward``); with autograd on, the
    gathered rows are added out of place: the same numbers, bit for bit."""
    torch.manual_seed(1)
    cfg = ForecastConfig(input_frames=(-4, -2, 0), horizon=3, grid=(32, 32), channels=(8, 16, 16),
                         prior="ctrv")
    net = ForecastNet(cfg).eval()
    rng = np.random.default_rng(1)
    x = torch.from_numpy(rng.integers(0, 4, (2, 3, 32, 32), dtype=np.uint8))
    pr = torch.from_numpy(rng.integers(0, 4, (2, 3, 32, 32), dtype=np.uint8))
    with torch.inference_mode():
        fast = net(x, pr)
    slow = net(x, pr)
    assert slow.requires_grad
    assert torch.equal(fast, slow.detach())


def test_one_hot_and_argmax_match_their_definitions_exactly():
    """``one_hot_inputs`` is the float of ``classes == c`` per frame-major plane; the class
    argmax is the lowest class of the largest logit (ties included: integer logits)."""
    from cobev.forecast.model import _argmax_classes, one_hot_inputs

    rng = np.random.default_rng(2)
    cls = torch.from_numpy(rng.integers(0, 4, (2, 3, 5, 7), dtype=np.uint8))
    got = one_hot_inputs(cls)
    assert got.dtype == torch.float32 and got.shape == (2, 12, 5, 7)
    for f in range(3):
        for c in range(4):
            assert torch.equal(got[:, 4 * f + c], (cls[:, f] == c).float())
    logits = torch.from_numpy(rng.integers(0, 3, (2, 3, 4, 5, 7)).astype(np.float32))
    want = np.argmax(logits.numpy(), axis=2)  # numpy: the first of equal maxima
    assert np.array_equal(_argmax_classes(logits).numpy(), want)
    assert (want > 0).any() and (logits.numpy() == logits.numpy().max(2, keepdims=True)).sum(2).max() > 1


def test_importing_cobev_sets_a_passive_openmp_wait_policy_unless_set():
    """``import cobev`` asks torch's OpenMP for sleeping waits before torch loads, and leaves a
    policy the environment set alone (cobev/__init__.py)."""
    import os
    import subprocess
    import sys

    code = "import os, cobev, torch; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert got == "PASSIVE"
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert got == "ACTIVE"
