"""``cobev.sensing.views``: the agent views the pipeline and the forecaster's training set share."""

from __future__ import annotations

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.pipeline import StageCache
from cobev.sensing import (
    forecast_inputs,
    never_seen,
    observation_sequence,
    scene_observation,
    seen_during,
    seen_future,
    seen_in_window,
)

SIM = SimConfig()
OFFSETS = (-20, -15, -10, -5, 0)
EGO, PED, SUPPORTER = 0, 1, 3  # the hidden_pedestrian fixture's agents (truck = 2)


def test_forecast_inputs_are_the_aligned_observation_sequence(hidden_pedestrian):
    rec = hidden_pedestrian()
    for agent, body in ((EGO, ()), (SUPPORTER, (EGO,))):
        got = forecast_inputs(rec, agent, 30, OFFSETS, SIM, body=body)
        ref = observation_sequence(rec, agent, 30 + np.array(OFFSETS), SIM, body=body)
        np.testing.assert_array_equal(np.stack(got), ref)
    # Frames before the recording's first (1) are clamped to it.
    got = forecast_inputs(rec, EGO, 8, OFFSETS, SIM)
    ref = observation_sequence(rec, EGO, np.maximum(8 + np.array(OFFSETS), 1), SIM)
    np.testing.assert_array_equal(np.stack(got), ref)


def test_seen_future_draws_only_the_agents_the_observer_saw(hidden_pedestrian):
    rec = hidden_pedestrian()
    np.testing.assert_array_equal(seen_in_window(rec, EGO, 30, 30, SIM.lidar),
                                  seen_during(rec, EGO, np.arange(1, 31), SIM.lidar))
    assert PED in never_seen(rec, EGO, 30, 30, SIM.lidar)  # hidden behind the truck
    assert PED not in never_seen(rec, SUPPORTER, 30, 30, SIM.lidar)  # seen past its front
    assert EGO not in never_seen(rec, EGO, 30, 30, SIM.lidar)

    def ped_occupied(agent, body, ground_truth=False):
        # At frame 36 the pedestrian has walked out of the truck's shadow, 1.1 m from the lane.
        fut = seen_future(rec, agent, 30, 10, 30, SIM, ground_truth, body)
        assert len(fut) == 10
        ob = scene_observation(rec, agent, 36, SIM, rec.state_at(agent, 30)[:3])[1]
        r, c, _ = ob.cell_from_world @ np.array([*rec.state_at(PED, 36)[:2], 1.0])
        return fut[5][int(r), int(c)] == BevClass.OCCUPIED

    assert not ped_occupied(EGO, ())  # the blind ego's truth forecaster knows nothing of it
    assert ped_occupied(EGO, (), ground_truth=True)  # ego*: every agent is known
    assert ped_occupied(SUPPORTER, (EGO,))


def test_the_views_share_one_cache_entry_per_frame(hidden_pedestrian):
    rec = hidden_pedestrian()
    cache = StageCache()
    a = forecast_inputs(rec, SUPPORTER, 30, OFFSETS, SIM, body=(EGO,), cache=cache)
    b = forecast_inputs(rec, SUPPORTER, 30, OFFSETS, SIM, body=(EGO,), cache=cache)
    assert all(x is y for x, y in zip(a, b, strict=True))
    f = seen_future(rec, SUPPORTER, 30, 10, 30, SIM, body=(EGO,), cache=cache)
    assert all(x is y for x, y in zip(f, seen_future(rec, SUPPORTER, 30, 10, 30, SIM,
                                                     body=(EGO,), cache=cache), strict=True))
    assert seen_in_window(rec, SUPPORTER, 30, 30, SIM.lidar, cache) is seen_in_window(
        rec, SUPPORTER, 30, 30, SIM.lidar, cache)
    # Uncached, the same values.
    np.testing.assert_array_equal(np.stack(f), np.stack(
        seen_future(rec, SUPPORTER, 30, 10, 30, SIM, body=(EGO,))))
