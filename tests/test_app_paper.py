"""Table 1 computed in the background on the loaded data (``cobev_app.model.paper``): the evaluation's
own aggregate over the index's first critical scenarios, shown in the Paper tab while it runs.
Browser-free (cobev_app.testing.headless); the real-browser check is in test_browser."""

from __future__ import annotations

import time

from test_app_scene import TEST_SETTINGS, free_port
from test_browser import STORY, demo_catalog

from cobev_app.model.paper import LiveTable1
from cobev_app.server import Dashboard
from cobev_app.testing.headless import HeadlessClient


def test_live_table1_aggregates_the_first_critical_scenarios():
    cat = demo_catalog()
    live = LiveTable1(cat, TEST_SETTINGS, n=2).start()
    live.job.thread.join(120)
    assert live.job.finished and live.job.error == ""
    critical = [e for e in cat.entries() if e.n_collide_unseen > 0]
    assert live.total == min(2, len(critical)) and live.done == live.total >= 1
    assert critical[0].scene == STORY  # the story scene ranks first
    rows = {(r.method, r.n_com): r for r in live.rows}
    for key in (("ego", 0), ("ego+all", 3), ("ego*", 0), ("ego+concern+uncertainty", 1)):
        assert key in rows, key
    for r in live.rows:
        assert r.n_scenarios == live.done
        assert 0.0 <= r.top1_ci_low <= r.top1 <= r.top1_ci_high <= 100.0
        assert 0.0 <= r.top10 <= 100.0 and r.links >= 0
    # On the story scene the blind ego's plan hits the hidden pedestrian and ego* (who sees
    # everything) does not: ego's rate is above ego*'s.
    assert rows[("ego", 0)].top1 > rows[("ego*", 0)].top1
    text = live.markdown()
    assert f"computed on {live.done} scenario(s) of this root" in text
    assert "forecaster **truth**" in text and "complete" in text
    assert "| ego | 0 |" in text and "| ego\\+all | 3 |" in text and "| ego\\* | 0 |" in text


def test_paper_tab_shows_the_table_and_its_progress():
    dash = Dashboard(demo_catalog(), port=free_port(), settings=TEST_SETTINGS, table_scenarios=1)
    client = HeadlessClient(dash.port)
    try:
        app = dash.wait_for_new_app(set(), timeout_s=60)
        assert app.table1 is dash.table1
        dash.table1.job.thread.join(120)
        assert dash.table1.job.finished and dash.table1.job.error == ""
        t0 = time.monotonic()
        while "complete" not in app.panels.paper.table1.content:
            assert time.monotonic() - t0 < 10, app.panels.paper.table1.content
            time.sleep(0.05)
        text = app.panels.paper.table1.content
        assert "computed on 1 scenario(s) of this root" in text and "| ego\\+all | 3 |" in text
        assert not app.panels.paper.progress.visible
    finally:
        client.close()
        dash.stop()


def test_no_background_table_when_off():
    dash = Dashboard(demo_catalog(), port=free_port(), settings=TEST_SETTINGS, table_scenarios=0)
    try:
        assert dash.table1 is None
    finally:
        dash.stop()
