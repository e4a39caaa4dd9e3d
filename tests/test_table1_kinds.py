"""Table 1's measurement layer: ties by expectation, the per-scenario record (progress, hard
braking, what the chosen plan hits), and rows per kind with paired bootstrap intervals."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cobev.evaluation.metrics import (
    MethodRecord,
    ScenarioRecord,
    hard_brakes,
    hit_attribution,
    occluder_index,
    path_length,
    scenario_record,
    topk_share,
    topk_weights,
)
from cobev.evaluation.table1 import COLUMNS, aggregate, markdown, write_csv
from cobev.planning import TIE_RULES, prioritize


def test_expected_ties_by_hand():
    # Groups: {0} (3.0), {1, 2, 3} (2.0, one collides), {4, 5} (1.0, both collide).
    scores = np.array([3.0, 2.0, 2.0, 2.0, 1.0, 1.0])
    colliding = np.array([False, True, False, False, True, True])
    ranking = prioritize(scores)
    share = {k: topk_share(colliding, scores, ranking, k) for k in (1, 2, 4, 5, 10)}
    assert share[1] == 0.0
    assert share[2] == pytest.approx((1 / 3) / 2)  # one slot for the group of 3, 1 collides
    assert share[4] == pytest.approx(1 / 4)  # the whole group of 3
    assert share[5] == pytest.approx((1 + 1) / 5)  # one slot for {4, 5}: both collide
    assert share[10] == pytest.approx(3 / 6)  # k > N: every candidate
    np.testing.assert_allclose(topk_weights(scores, ranking, 2), [1, 1 / 3, 1 / 3, 1 / 3, 0, 0])
    # The named rules and a method without scores use the ranking as it is.
    assert topk_share(colliding, scores, np.array([1, 0, 2, 3, 4, 5]), 1, "seeded") == 1.0
    assert topk_share(colliding, None, np.array([4, 0, 1, 2, 3, 5]), 1) == 1.0
    # A ranking that does not follow its scores is scored as it is, too.
    assert topk_share(colliding, scores, np.array([4, 0, 1, 2, 3, 5]), 1) == 1.0
    assert TIE_RULES[-1] == "expected"
    from cobev.pipeline import PipelineSettings

    assert PipelineSettings().tie_rule == "expected"


def test_the_mean_of_seeded_orders_converges_to_the_expectation():
    rng = np.random.default_rng(3)
    scores = rng.integers(0, 4, 64).astype(float)  # four big tied groups
    colliding = rng.random(64) < 0.4
    n_perm = 2000
    for k in (1, 10):
        draws = np.array([colliding[prioritize(scores, rng.permutation(64))[:k]].mean()
                          for _ in range(n_perm)])
        expected = topk_share(colliding, scores, prioritize(scores), k)
        se = max(draws.std(ddof=1), 1e-3) / np.sqrt(n_perm)
        assert abs(draws.mean() - expected) < 4 * se, (k, draws.mean(), expected)


def test_progress_braking_and_attribution_by_hand():
    # Straight at 1 m/s per 0.1 s step: 3 steps, 0.3 m.
    poses = np.array([[[0.1 * (i + 1), 0.0, 0.0] for i in range(3)]])
    assert path_length(np.zeros(2), poses)[0] == pytest.approx(0.3)
    # At 8 m/s: -6 and -3.6 m/s^2 brake hard, -2.4 and 0 do not; a stopped ego never brakes,
    # and one at 0.2 m/s stops within a step at -2 m/s^2.
    acc = np.array([-6.0, -3.6, -2.4, 0.0])
    assert list(hard_brakes(8.0, acc, 0.1, 10)) == [True, True, False, False]
    assert not hard_brakes(0.0, acc, 0.1, 10).any()
    assert not hard_brakes(0.2, acc, 0.1, 10).any()
    # Candidate 0 hits agent 5 (never seen, pedestrian) at step 1 and agent 7 (seen occluder)
    # later; candidate 1 hits agents 6 (seen vehicle) and 7 at the same first step; 2 nothing.
    hits = np.zeros((3, 4, 3), bool)  # (N, T, K) over agents (5, 6, 7)
    hits[0, 1, 0] = hits[0, 3, 2] = True
    hits[1, 2, 1] = hits[1, 2, 2] = True
    seen = np.zeros(8, bool)
    seen[[6, 7]] = True
    ped = np.zeros(8, bool)
    ped[5] = True
    att = hit_attribution(hits, np.array([5, 6, 7]), seen, ped, occluder=7)
    np.testing.assert_allclose(att, [[1, 0, 1, 0, 0], [0, 1, 0, 0.5, 0.5], [0, 0, 0, 0, 0]])


def _occluded(make_recording, hidden_pedestrian):
    """The hidden-pedestrian scene as a twin: its truck and pedestrian are added tracks A1, PA1."""
    from cobev.data.recording import Recording

    base = hidden_pedestrian()
    keep = [base.index_of(t) for t in ("1", "3")]
    tracks = []
    for i, tid in [(keep[0], "1"), (keep[1], "3"), (base.index_of("2"), "A1"),
                   (base.index_of("P1"), "PA1")]:
        f, st = base.track(i)
        tracks.append({"id": tid, "type": str(base.agent_types[i]), "length": base.length[i],
                       "width": base.width[i], "frames": f, "state": st})
    own = make_recording(tracks[:2])
    added = make_recording(tracks[2:])
    rec = own.with_added_tracks(added)
    assert isinstance(rec, Recording) and list(rec.track_ids[-2:]) == ["A1", "PA1"]
    return rec


def test_a_scenario_record_on_a_twin(make_recording, hidden_pedestrian):
    from cobev.evaluation.scenario import evaluate_scenario
    from cobev.pipeline import PipelineSettings, StageCache
    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = _occluded(make_recording, hidden_pedestrian)
    cs = SimpleNamespace(recording=rec, kind="augmented")
    assert occluder_index(cs) == rec.index_of("A1")
    assert occluder_index(SimpleNamespace(recording=rec, kind="identified")) is None
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    settings = PipelineSettings(forecaster="truth", all_modes=False)
    keys = [("ego", 0), ("ego*", 0), ("randTraj", 0), ("ego+all", 3)]
    cache = StageCache()
    res = evaluate_scenario(rec, sc, settings, methods=keys, cache=cache)
    r = scenario_record(res, rec, settings, kind="twin-crossing", twin=True, n_collide_unseen=5,
                        occluder=occluder_index(cs), cache=cache)
    assert r.ego_progress_m == pytest.approx(10.0)  # 10 m/s for 1 s
    assert r.kind == "twin-crossing" and not r.unavoidable and r.n_colliding == res.colliding.sum()
    for key, m in r.methods.items():
        d = res.methods[key]
        assert m.top1 == pytest.approx(topk_share(res.colliding, d.scores, d.ranking, 1))
        assert m.hits[0] + m.hits[1] == pytest.approx(m.top1)
        assert sum(m.hits[2:]) == pytest.approx(m.top1)
        assert 0 <= m.progress_m <= 15 and 0 <= m.hard_brake <= 1
    # The blind ego's plan hits the pedestrian it never saw; ego* (sees everything) does not.
    ego = r.methods[("ego", 0)]
    assert ego.top1 > 0 and ego.hits[0] == pytest.approx(ego.top1)
    assert ego.hits[2] == pytest.approx(ego.top1)
    assert r.methods[("ego*", 0)].top1 < ego.top1
    # The record is small: it crosses the process pool and Ray.
    import pickle

    assert len(pickle.dumps(r)) < 4000


def _rec(kind, frame, tops, n_colliding=1, progress=5.0):
    """A record with methods -> top-1 share (top-10 = top-1 / 2, first hit a seen vehicle)."""
    methods = {key: MethodRecord(t, t / 2, 1, 8, progress, 0.5, (0.0, t, 0.0, t, 0.0))
               for key, t in tops.items()}
    return ScenarioRecord(("S", "r", frame, "e"), kind, kind.startswith("twin"), 1, ("x",), 4,
                          n_colliding, 10.0, methods)


def test_rows_per_kind_with_paired_intervals(tmp_path, monkeypatch):
    import cobev.pipeline.methods as methods

    monkeypatch.setattr(methods, "CONTROLS", (("ego", 0), ("ego+caution", 0), ("absent", 0)))
    rng = np.random.default_rng(0)
    recs = []
    kinds = ["natural"] * 6 + ["natural-resolvable"] * 5 + ["twin-crossing"] * 8
    for i, kind in enumerate(kinds):
        e = float(rng.random() < 0.6)
        recs.append(_rec(kind, i, {("ego", 0): e, ("ego+caution", 0): e * float(i % 2),
                                   ("ego+concern", 2): 0.0, ("ego+concern[argmax]", 2): 0.0,
                                   ("randTraj", 0): 1.0}))
    recs.append(_rec("twin-crossing", 99, {k: 1.0 for k in recs[0].methods}, n_colliding=4))
    rows = aggregate(recs, seed=1)
    by = {(r.kind, r.method, r.n_com): r for r in rows}
    assert [k for k in dict.fromkeys(r.kind for r in rows)] == [
        "natural", "natural-resolvable", "twin-crossing", "all"]  # no twin-parallel scenario
    assert by[("natural", "ego", 0)].n_scenarios == 11  # natural holds the resolvable ones
    assert by[("natural-resolvable", "ego", 0)].n_scenarios == 5
    tw = by[("twin-crossing", "ego", 0)]
    assert tw.n_scenarios == 8 and tw.n_unavoidable == 1  # every candidate collides: left out
    assert by[("all", "ego", 0)].n_scenarios == 19 and by[("all", "ego", 0)].n_unavoidable == 1
    ego_top1 = 100 * np.mean([r.methods[("ego", 0)].top1 for r in recs[:-1]])
    assert by[("all", "ego", 0)].top1 == pytest.approx(ego_top1)
    # Identical decisions get identical intervals (one set of resamples per kind).
    a, b = by[("all", "ego+concern", 2)], by[("all", "ego+concern[argmax]", 2)]
    assert (a.top1_ci_low, a.top1_ci_high) == (b.top1_ci_low, b.top1_ci_high)
    # Headline rows: differences to ego and to the best control present (ego+caution here).
    assert a.best_control == "ego+caution"
    assert a.diff_ego == pytest.approx(-ego_top1)
    assert a.diff_ego_lo <= a.diff_ego <= a.diff_ego_hi < 0
    caution = by[("all", "ego+caution", 0)]
    assert a.diff_control == pytest.approx(-caution.top1)
    assert a.diff_control_lo <= a.diff_control <= a.diff_control_hi
    assert np.isnan(b.diff_ego) and b.best_control == ""  # not a headline row
    # Costs and attribution.
    assert tw.progress_m == 5.0 and tw.progress_rel == 50.0 and tw.hard_brake_pct == 50.0
    assert tw.hit_seen_pct == 100.0 and tw.hit_vehicle_pct == 100.0 and tw.hit_unseen_pct == 0.0
    # CSV and Markdown.
    write_csv(rows, tmp_path / "table.csv")
    head = (tmp_path / "table.csv").read_text().splitlines()[0].split(",")
    assert tuple(head) == COLUMNS and "kind" in head
    md = markdown(rows, "# T", {"twin-parallel": 2})
    assert "## twin-crossing: 8 scenarios scored, 1 unavoidable left out" in md
    assert "## twin-parallel: no scenario scored, 2 unavoidable left out" in md
    assert "vs ego+caution" in md and "[5.8]" in md
    # The same records give the same table (deterministic bootstrap).
    assert aggregate(recs, seed=1) == rows


def test_results_without_kinds_give_one_all_row_set():
    from test_planning_evaluation import _result

    from cobev.pipeline import Decision

    collides = np.array([True, False, False, True])
    # Scores tie candidates 0 and 1 at the top: the expectation counts half a collision.
    tied = _result(("s", "r", 1, "e"), collides, {
        ("ego", 0): Decision(np.array([0, 1, 2, 3]), (), 0, np.array([1.0, 1.0, 0.0, 0.0])),
    })
    rows = aggregate([tied])
    assert [(r.kind, r.method) for r in rows] == [("all", "ego")]
    assert rows[0].top1 == 50.0 and np.isnan(rows[0].progress_m)
    assert aggregate([tied], tie_rule="seeded")[0].top1 == 100.0


def test_originals_are_their_own_kind_and_stay_out_of_all():
    from cobev.evaluation.table1 import in_kind

    assert in_kind("original", "original") and not in_kind("original", "all")
    assert in_kind("twin-crossing", "all") and not in_kind("original", "natural")
    # Two twins (ego collides in one) and the originals of their windows, where the ego keeps
    # going (8 m in 1 s) and the braking control stops short (4 m).
    recs = [_rec("twin-crossing", 1, {("ego", 0): 1.0, ("ego+brake", 0): 0.0}),
            _rec("twin-crossing", 2, {("ego", 0): 0.0, ("ego+brake", 0): 0.0})]
    for frame in (1, 2):
        r = _rec("original", frame, {("ego", 0): 0.0, ("ego+brake", 0): 0.0}, n_colliding=0)
        r.methods[("ego", 0)] = r.methods[("ego", 0)]._replace(progress_m=8.0, hard_brake=0.0)
        r.methods[("ego+brake", 0)] = r.methods[("ego+brake", 0)]._replace(progress_m=4.0,
                                                                           hard_brake=1.0)
        recs.append(r)
    by = {(r.kind, r.method): r for r in aggregate(recs, seed=0)}
    assert by[("all", "ego")].n_scenarios == 2 and by[("all", "ego")].top1 == 50.0
    orig = by[("original", "ego+brake")]
    assert orig.n_scenarios == 2 and orig.top1 == 0.0
    assert orig.progress_m == 4.0 and orig.progress_rel == 40.0 and orig.hard_brake_pct == 100.0
    assert by[("original", "ego")].progress_m == 8.0


def test_caps_count_critical_scenarios_and_keep_their_originals():
    from cobev.evaluation.collect import cap_critical, window_key

    assert window_key("S", "000+aug-crossing", 40, "7") == window_key("S", "000", 40.0, 7)
    # (name, is original, window): twins of windows a and b, a natural window c, originals.
    items = [("a-cross", False, "a"), ("a-par", False, "a"), ("a0", True, "a"),
             ("b-cross", False, "b"), ("b0", True, "b"), ("c", False, "c")]
    got = cap_critical(items, 3, lambda it: (it[1], it[2]))
    assert [it[0] for it in got] == ["a-cross", "a-par", "a0", "b-cross", "b0"]
    assert [it[0] for it in cap_critical(items, 2, lambda it: (it[1], it[2]))] == [
        "a-cross", "a-par", "a0"]
    assert cap_critical(items, None, lambda it: (it[1], it[2])) == items
