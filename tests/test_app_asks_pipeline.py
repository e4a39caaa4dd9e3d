"""The dashboard asks ``cobev`` instead of working the science out again (issue 23, "The
house"): which candidate hits whom (``ScenarioResult.collisions``, the pipeline's one collision
stage), the agents the ego never saw (``ScenarioResult.unseen``, the stage
``cobev.pipeline.ego_unseen``) and the vehicles that may be switched on as supporters (the
window rule's ``cobev.scenarios.windows.supporter_pool``). Browser-free."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
from test_app_scene import TEST_SETTINGS, ego_entry, road_catalog

from cobev.pipeline import MODES, ego_unseen
from cobev.scenarios.windows import supporter_pool
from cobev.sensing import seen_during
from cobev_app.model.results import banner_html, decision, results_markdown, unseen_summary
from cobev_app.model.session import Session

APP = Path(__file__).resolve().parents[1] / "app"
# The modules (``cobev.scenarios.identify`` is also the name of a function there).
RUN = importlib.import_module("cobev.pipeline.run")
IDENTIFY = importlib.import_module("cobev.scenarios.identify")
#: What the result (or the window rule) holds: the dashboard never calls these itself.
DERIVATIONS = {"seen_during", "scenario_collisions", "candidate_collisions", "eligible_vehicles"}


def test_the_dashboard_derives_no_collision_visibility_or_supporter_pool_itself():
    used = []
    for path in sorted(APP.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.Attribute):
                names = [node.attr]
            used += [f"{path.relative_to(APP)}:{node.lineno} {n}" for n in names
                     if n in DERIVATIONS]
    assert used == []


def test_one_collision_stage_per_recording_and_the_result_holds_it(monkeypatch):
    cat = road_catalog()
    entry = ego_entry(cat)  # the index (identify, every window) is built before counting
    calls = []
    real = IDENTIFY.scenario_collisions

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    # Both names it goes by: the pipeline's, and identify's (where a second cache found it).
    monkeypatch.setattr(RUN, "scenario_collisions", counted)
    monkeypatch.setattr(IDENTIFY, "scenario_collisions", counted)
    s = Session(cat, TEST_SETTINGS)
    s.load(entry)
    for m in MODES:
        decision(s, m)
    results_markdown(s), banner_html(s), unseen_summary(s)
    for t in (-5, 0, 5):
        s.frame_view(t)
    assert len(calls) == 1  # every mode, every panel, every frame: one collision stage
    res = s.result(all_modes=False)
    assert res.collisions is s.result(all_modes=False, mode="ego").collisions
    np.testing.assert_array_equal(res.colliding, res.collisions.candidate_collides)
    # Never seen: the ego's lidar hit them at no observation frame (the ego itself excluded).
    sc = s.scenario0
    want = ~seen_during(s.recording, sc.ego, sc.obs_frames, TEST_SETTINGS.sim.lidar)
    want[sc.ego] = False
    np.testing.assert_array_equal(res.unseen, want)
    np.testing.assert_array_equal(ego_unseen(s.recording, sc, TEST_SETTINGS.sim.lidar), want)
    view = s.frame_view(0)
    np.testing.assert_array_equal(view.unseen, res.unseen[view.agent_index])
    assert res.unseen.any()  # the hidden pedestrian


def test_the_vehicles_offered_as_supporters_are_the_window_rule_s_pool():
    cat = road_catalog()
    s = Session(cat, TEST_SETTINGS)
    s.load(ego_entry(cat))
    sc = s.scenario0
    pool = supporter_pool(s.base, int(sc.frame0), sc.ego, cat.window)
    assert set(sc.comm) <= set(pool.tolist())  # make_scenario drew the seeded ones from it
    assert s.comm_choices[: len(sc.comm)] == sc.comm  # the scenario's own first
    assert set(s.comm_choices) == set(pool.tolist()) and len(pool) <= 8
    before = s.comm_choices
    s.add_occluder()  # a parked truck over the whole window: a vehicle, never a supporter
    assert s.comm_choices == before
