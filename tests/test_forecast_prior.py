"""The motion-prior forecaster: wiring of the ctrv prior, its samples, and the "seen" target."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cobev.classes import BevClass
from cobev.forecast import ForecastConfig, ForecastNet, forecast, load_forecaster, save_forecaster
from cobev.forecast.cv import CV_VARIANTS, cv_masks
from cobev.forecast.dataset import ForecastSamples, toy_samples
from cobev.forecast.model import PRIOR_GAIN
from cobev.forecast.prior import prior_masks, prior_tag
from cobev.forecast.train import FitConfig, fit

SMALL = ForecastConfig(input_frames=(-4, -2, 0), horizon=3, grid=(32, 32), channels=(8, 16, 16),
                       prior="ctrv")


def _moving_box() -> np.ndarray:
    """(3, 32, 32): a 2 x 2 box moving 1 cell per frame along the columns, seen from the centre
    (EMPTY everywhere else, one SHADOW cell behind it so the row counts as occluded vision)."""
    x = np.zeros((3, 32, 32), np.uint8)
    for i, c in enumerate((4, 6, 8)):  # frames -4, -2, 0: 2 cells per 2 frames
        x[i, 4:6, c : c + 2] = BevClass.OCCUPIED
        x[i, 0, 0] = BevClass.SHADOW
    return x


def _zero_learned_paths(model: ForecastNet) -> None:
    """Silence everything but the prior skip: the net's output is then the prior alone."""
    with torch.no_grad():
        for m in (model.head, model.skip):
            m.weight.zero_()
            m.bias.zero_()


def test_a_net_with_silent_learned_paths_forecasts_its_ctrv_prior():
    torch.manual_seed(0)
    model = ForecastNet(SMALL)
    _zero_learned_paths(model)
    x = _moving_box()
    want = cv_masks(x, np.array(SMALL.input_frames), SMALL.horizon, SMALL.resolution_m,
                    CV_VARIANTS["ctrv"])
    fc = forecast(model, x)
    np.testing.assert_array_equal(fc.M, want)
    # The box moves one cell per frame: at t = 3 it spans columns 11-12.
    assert set(np.nonzero(fc.M[2] == BevClass.OCCUPIED)[1]) == {11, 12}
    # P of the prior's class is softmax of (gain, 0, 0, 0): e^3 / (e^3 + 3) = 0.870.
    p = np.take_along_axis(fc.P, fc.M[:, None].astype(np.int64), axis=1)
    np.testing.assert_allclose(p, np.exp(PRIOR_GAIN) / (np.exp(PRIOR_GAIN) + 3), atol=1e-5)


def test_the_prior_given_or_computed_from_the_inputs_is_the_same():
    torch.manual_seed(0)
    model = ForecastNet(SMALL).eval()
    x = np.stack([_moving_box(), np.roll(_moving_box(), 7, axis=1)])
    prior = prior_masks(x, SMALL)
    with torch.inference_mode():
        a = model(torch.from_numpy(x))
        b = model(torch.from_numpy(x), torch.from_numpy(prior))
    torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="reads no prior"):
        prior_masks(x, ForecastConfig())


def test_rows_without_shadow_get_a_shadowless_prior():
    x = _moving_box()
    x[x == BevClass.SHADOW] = BevClass.EMPTY  # ground-truth vision: no SHADOW anywhere
    got = prior_masks(x[None], SMALL)[0]
    assert not (got == BevClass.SHADOW).any()
    occluded = prior_masks(_moving_box()[None], SMALL)[0]
    assert (occluded == BevClass.SHADOW).any()  # the moving box shadows cells behind it


def test_old_weights_read_as_no_prior_and_prior_weights_round_trip(tmp_path):
    d = ForecastConfig().to_dict()
    d.pop("prior")
    d.pop("resolution_m")
    assert ForecastConfig.from_dict(d).prior == "none"
    with pytest.raises(ValueError, match="prior"):
        ForecastConfig(prior="flow")
    torch.manual_seed(0)
    model = ForecastNet(SMALL)
    path = save_forecaster(tmp_path / "w.pt", model)
    loaded, cfg = load_forecaster(path)
    assert cfg == SMALL
    x = _moving_box()
    np.testing.assert_allclose(forecast(loaded, x).P, forecast(model, x).P, atol=1e-6)


def test_samples_carry_their_prior_through_subset_concat_and_npz(tmp_path):
    s = toy_samples(5, SMALL, seed=1).with_prior(SMALL)
    assert s.prior is not None and s.prior.shape == s.y.shape
    np.testing.assert_array_equal(s.prior, prior_masks(s.x, SMALL))
    both = ForecastSamples.concatenate([s.subset(np.array([0, 1])), s.subset(np.array([4]))])
    np.testing.assert_array_equal(both.prior, s.prior[[0, 1, 4]])
    back = ForecastSamples.load(s.save(tmp_path / "s.npz"))
    np.testing.assert_array_equal(back.prior, s.prior)
    with pytest.raises(ValueError, match="prior"):
        ForecastSamples(s.x, s.y, s.source, s.frame0, s.prior[:, :1])


def test_a_prior_cached_by_other_prior_code_or_config_is_computed_again(tmp_path):
    s = toy_samples(3, SMALL, seed=2).with_prior(SMALL)
    assert s.prior_of == prior_tag(SMALL) and s.with_prior(SMALL) is s  # fresh: kept
    back = ForecastSamples.load(s.save(tmp_path / "s.npz"))
    assert back.prior_of == s.prior_of and back.with_prior(SMALL) is back
    # A cache written before the tag existed (or by another prior) holds a stale prior: here
    # all EMPTY, which the ctrv of these inputs is not. It is recomputed, not trusted.
    stale = ForecastSamples(s.x, s.y, s.source, s.frame0, np.zeros_like(s.prior))
    redone = stale.with_prior(SMALL)
    assert redone is not stale and redone.prior_of == prior_tag(SMALL)
    np.testing.assert_array_equal(redone.prior, s.prior)
    assert not np.array_equal(stale.prior, s.prior)
    mixed = ForecastSamples.concatenate([s, stale])
    assert mixed.prior is None and mixed.prior_of == ""
    # The tag names what the prior depends on: another motion model or input frames differ.
    other = dataclasses.replace(SMALL, input_frames=(-10, -5, 0))
    assert prior_tag(other) != prior_tag(SMALL)


def test_fit_with_the_prior_starts_at_ctrv_and_lowers_the_loss():
    train = toy_samples(24, SMALL, seed=2)
    res = fit(train, toy_samples(8, SMALL, seed=3), SMALL,
              FitConfig(epochs=3, batch_size=4, lr=3e-3, num_threads=1, progress=False))
    losses = [h["train_loss"] for h in res.history]
    assert losses[-1] < losses[0]
    assert res.metrics["iou_occupied"] > 0.3


def test_seen_target_is_the_truth_forecast_the_planner_gets(hidden_pedestrian):
    from cobev.config import SimConfig
    from cobev.forecast.dataset import scenario_samples
    from cobev.pipeline import PipelineSettings, agent_forecasts
    from cobev.pipeline.forecasts import ForecastRequest
    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = hidden_pedestrian()
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    assert sc.comm, "the fixture's supporter must be a communicator"
    cfg = ForecastConfig()
    seen = scenario_samples(rec, [sc], cfg, SimConfig(), 0, target="seen")
    obs = scenario_samples(rec, [sc], cfg, SimConfig(), 0, target="observation")
    settings = PipelineSettings(sim=SimConfig(), forecaster="truth")
    agents = (sc.ego, *sc.comm)
    truth = agent_forecasts(rec, sc, [ForecastRequest(a, False, "truth") for a in agents], settings)
    for i, a in enumerate(agents):
        np.testing.assert_array_equal(seen.y[i], truth[ForecastRequest(a, False, "truth")].forecast.M)
    # The ego's inputs are the same rasters either way (it is no one's planner body); its
    # targets differ: "seen" draws every box it saw in full, and not the pedestrian it never saw.
    np.testing.assert_array_equal(seen.x[0], obs.x[0])
    assert not np.array_equal(seen.y[0], obs.y[0])
    with pytest.raises(ValueError, match="target"):
        scenario_samples(rec, [sc], cfg, SimConfig(), 0, target="future")


def test_twin_samples_add_the_occluder_and_pedestrian_to_windows_of_the_recording():
    from cobev.config import SimConfig
    from cobev.data.synthetic import generate_scene
    from cobev.forecast.build import BuildConfig, twin_samples
    from cobev.forecast.dataset import scenario_samples
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    rec, roadmap = generate_scene("SYN_Intersection", seed=1000, duration_s=40.0)
    scen = make_scenarios(rec, WindowConfig(stride_frames=10), seed=0)
    cfg = ForecastConfig()
    twins = twin_samples(rec, roadmap, scen, cfg, BuildConfig(twins_per_recording=2), SimConfig(), 5)
    assert len(twins) == 2
    for t in twins:
        # One window: its ego and at least one supporter (a twin needs one), one t = 0.
        assert set(t.source.tolist()) == {5} and len(t) >= 2 and len(set(t.frame0.tolist())) == 1
        same = [sc for sc in scen if sc.frame0 == t.frame0[0] and len(sc.comm) + 1 == len(t)]
        assert same
        # The added truck and pedestrian change what the window's agents see.
        for sc in same:
            assert not np.array_equal(t.x, scenario_samples(rec, [sc], cfg, SimConfig(), 5).x)
    # A map is needed: without one, samples_from_recordings makes no twins.
    from cobev.forecast.build import samples_from_recordings

    bcfg = BuildConfig(scenarios_per_recording=1, twins_per_recording=2)
    assert len(samples_from_recordings([rec], cfg, bcfg, progress=False)) == len(
        samples_from_recordings([rec], cfg, BuildConfig(scenarios_per_recording=1), progress=False))
