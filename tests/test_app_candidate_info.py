"""A candidate in numbers (``cobev_app.model.candidate_info``) and the Talk tab's plot data
(``cobev_app.gui.plots``), read from the pipeline's result on the story scene of
``test_browser`` (ego 1 at 10 m/s, P1 hidden behind truck 2 steps into its lane, car 3 sees
it). Browser-free; the browser side is ``tests/test_browser_features.py``."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import _hidden_pedestrian_tracks, _recording_from_tracks
from test_app_scene import TEST_SETTINGS
from test_browser import STORY, story_source

from cobev_app.gui.plots import bytes_data, concern_data, fused_data
from cobev_app.model.candidate_info import (
    candidate_info,
    candidate_markdown,
    ego_star_note,
    pick_candidate,
    talk_markdown,
)
from cobev_app.model.catalog import Catalog, InMemorySource
from cobev_app.model.playlist import Outcome
from cobev_app.model.results import decision
from cobev_app.model.session import Session


def story_session(tracks=None) -> Session:
    src = story_source() if tracks is None else InMemorySource(
        {STORY: (story_source().map(STORY), {"000": _recording_from_tracks(tracks, STORY)})})
    cat = Catalog([src])
    e = next(e for e in cat.entries() if (e.frame0, e.ego_id) == (30, "1"))
    s = Session(cat, TEST_SETTINGS)
    s.load(e)
    return s


@pytest.fixture(scope="module")
def story():
    return story_session()


def test_the_ego_alone_s_plan_in_numbers(story):
    """The ego alone picks candidate 44, which runs into P1 (a pedestrian the ego never saw)
    at the last planning step: rank 1, the ego's own score is the fused score, no u."""
    s = story
    s.set_mode("ego")
    res = s.result(all_modes=False)
    info = candidate_info(s, decision(s, "ego").candidate)
    assert (info.candidate, info.rank, info.count) == (44, 1, 64)
    assert [(a.track_id, a.role, a.u) for a in info.agents] == [("1", "ego", None)]
    assert info.fused == info.agents[0].score == pytest.approx(res.tables[s.scenario0.ego]
                                                               .min_score()[44])
    assert [(h.track_id, h.kind, h.seen, h.step, h.seconds) for h in info.hits] == [
        ("P1", "pedestrian", False, 10, pytest.approx(1.0))]
    text = candidate_markdown(info)
    assert "rank **1** of 64 in ego only (the chosen plan)" in text
    assert "P1 (pedestrian, never seen) at step 10 (+1.0 s)" in text


def test_uncertainty_aware_scores_add_up_to_the_fused_score(story):
    """In the paper's mode the same candidate 44 has another rank; the ego's and its link's
    u x score add up to the pipeline's fused score (Eq. 15), and naive sums the scores of the
    ego and both supporters (Eq. 13)."""
    s = story
    s.set_mode("uncertainty")
    res = s.result(all_modes=False)
    info = candidate_info(s, 44)
    assert info.rank == int(np.flatnonzero(res.ranking == 44)[0]) + 1 > 1
    assert [a.role for a in info.agents] == ["ego", "link"] and info.uses_u
    assert [a.track_id for a in info.agents[1:]] == [str(s.base.track_ids[a]) for a in res.links]
    assert sum(a.u * a.score for a in info.agents) == pytest.approx(res.scores[44], abs=1e-5)
    assert "| u (Eq. 16) |" in candidate_markdown(info)
    naive = candidate_info(s, 44, "naive")
    assert [a.track_id for a in naive.agents] == ["1", "2", "3"] and not naive.uses_u
    assert sum(a.score for a in naive.agents) == pytest.approx(naive.fused, abs=1e-5)
    chosen = candidate_info(s, int(res.ranking[0]))
    assert chosen.rank == 1 and chosen.safe and "Safe: its box overlaps no agent" in (
        candidate_markdown(chosen))
    with pytest.raises(ValueError, match="candidate 64 is not one of 0..63"):
        candidate_info(s, 64)


def test_a_click_on_a_candidate_s_line_picks_it(story):
    res = story.result(all_modes=False)
    start = res.forecasts[story.scenario0.ego].pose[:2]
    ends = res.candidates_world[:, -1, :2]
    gap = np.linalg.norm(ends[:, None] - ends[None], axis=-1) + np.eye(len(ends)) * 1e9
    lone = int(np.argmax(gap.min(axis=1)))  # the end farthest from every other end
    heading = res.candidates_world[lone, -1, 2]
    beyond = ends[lone] + 0.4 * np.array([np.cos(heading), np.sin(heading)])
    assert pick_candidate(res, beyond) == lone  # 0.4 m past its end, its line is the nearest
    assert pick_candidate(res, ends[lone] + 3.0 * np.array([np.cos(heading), np.sin(heading)])
                          ) is None  # nothing within 1 m
    assert pick_candidate(res, start) == int(res.ranking[0])  # every line starts there


def test_ego_star_s_collision_with_an_agent_never_seen_is_explained():
    """P9 steps into the ego's lane only after t = 0 (absent at every observed frame): every
    candidate hits it, ego* included, and the note says why (not occlusion)."""
    tracks = _hidden_pedestrian_tracks()
    f = np.arange(31, 61)
    tracks.append({"id": "P9", "type": "pedestrian/bicycle", "length": 1.0, "width": 1.0,
                   "frames": f, "state": np.tile([9.0, 0.0, 0.0, 0.0, 0.0], (len(f), 1))})
    s = story_session(tracks)
    s.set_mode("ego*")
    assert decision(s, "ego*").hit_unseen == ("P9",)
    note = ego_star_note(s)
    assert note.startswith("**Why ego\\* hits P9**")
    assert "P9 enters the recording only after t = 0" in note
    assert note.endswith("Every one of its 64 candidates collides: no plan avoids it.")
    assert note in talk_markdown(s)
    s.set_mode("uncertainty")
    assert note not in talk_markdown(s)


def test_the_talk_words_define_supporter_and_link_and_explain_the_options(story):
    s = story
    s.set_extraction("max")
    text = talk_markdown(s)
    assert "A **supporter** is an agent that could talk to the ego; a **link** is a supporter" in text
    assert "Extraction **max**: each agent scores a candidate by the largest SDF value" in text
    assert "Selection rule **more\\_concerned**: links every supporter more concerned" in text
    s.set_extraction("min")
    assert ego_star_note(s) == ""  # on the story ego* is safe: nothing to explain


def test_plot_data_are_the_result_s_numbers(story):
    s = story
    s.set_mode("uncertainty")
    res = s.result(all_modes=False)
    c = concern_data(res)
    ego, (two, three) = s.scenario0.ego, s.state.comm
    np.testing.assert_allclose(c["w"], [res.concern[a] for a in (ego, two, three)])
    np.testing.assert_allclose(c["threshold"], res.concern[ego])
    assert res.links == (three,)  # car 3, which sees P1, is more concerned than the ego
    assert np.isnan(c["linked"][:2]).all() and c["linked"][2] == res.concern[three]
    f = fused_data(res, picked=44)
    np.testing.assert_allclose(f["fused"], np.sort(res.scores)[::-1])
    assert f["chosen"][0] == res.scores[res.ranking[0]] and np.isnan(f["chosen"][1:]).all()
    k = int(np.flatnonzero(res.ranking == 44)[0])
    assert np.flatnonzero(~np.isnan(f["picked"])).tolist() == [k]
    assert np.isnan(f["colliding"]).sum() == int((~res.colliding).sum())
    o = {"a": Outcome((("uncertainty", False),), (("uncertainty", 1),), (("uncertainty", 536),)),
         "b": Outcome((("uncertainty", True),), (("uncertainty", 1),), (("uncertainty", 536),)),
         "c": Outcome((("uncertainty", True),), (("uncertainty", 1),), (("uncertainty", 280),))}
    b = bytes_data(o, "uncertainty", here=(0, True))
    assert b["x"].tolist() == [0, 280, 536] and b["n"].tolist() == [0, 1, 2]
    assert np.isnan(b["share"][0]) and b["share"][1:].tolist() == [100.0, 50.0]
    assert b["here"][0] == 100.0 and np.isnan(b["here"][1:]).all() and b["scenarios"] == 3


def test_the_panels_say_supporter_and_link_as_defined(story):
    """One pair of words (issue 23: "communicator / supporter / linked" were used
    interchangeably): a supporter could talk, a link is a supporter whose scores the ego
    receives. On the story car 3 is a link, truck 2 a supporter the rule leaves out."""
    from cobev_app.model.results import results_markdown, selection_markdown, title_markdown

    s = story
    s.set_mode("uncertainty")
    two, three = s.state.comm
    assert selection_markdown(s, three).startswith("**selected 3**: supporter \\(on\\) and link")
    assert selection_markdown(s, two).startswith("**selected 2**: supporter \\(on\\)\\, not linked")
    table = results_markdown(s)
    assert "| 3 | link |" in table and "| 2 | supporter, not linked |" in table
    assert title_markdown(s).endswith("2 supporter(s) on")
    assert "communicat" not in " ".join((table, title_markdown(s), talk_markdown(s)))
