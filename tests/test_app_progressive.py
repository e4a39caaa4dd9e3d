"""The progressive scenario index: on a new data root the first rows are published (and a
scenario opens) long before the whole index is mined, and later rows only extend the dropdown:
what a client has open never changes under it. Browser-free (cobev_app.testing.headless)."""

from __future__ import annotations

import dataclasses
import threading
import time

import pytest
from test_app_scene import TEST_SETTINGS, free_port
from test_browser import STORY, story_source

from cobev.data import write_map, write_recording
from cobev_app.model import index as idx
from cobev_app.model.catalog import Catalog
from cobev_app.server import Dashboard
from cobev_app.testing.headless import HeadlessClient

RECORDINGS = ("000", "001", "002")


def wait_until(pred, timeout_s: float = 30.0, what: str = "condition") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.05)


def write_story_root(root):
    """A data root of the story scene with three recordings (the same tracks under three
    names), written in the INTERACTION v1.0 layout; ``root``."""
    src = story_source()
    (root / "maps").mkdir(parents=True)
    write_map(src.map(STORY), root / "maps" / f"{STORY}.osm_xy")
    rec = src.load(STORY, "000")
    for name in RECORDINGS:
        write_recording(dataclasses.replace(rec, name=name), root)
    return root


def hold_after_first(monkeypatch) -> threading.Event:
    """Hold the mining of every recording but the first until the returned event is set (its
    ``held`` lists the recordings that reached the gate)."""
    release = threading.Event()
    real = idx.window_rows
    held: list[str] = []

    def gated(recording, roadmap, scene, rec_name, items, cfg, rows=None):
        if rec_name != RECORDINGS[0]:
            held.append(rec_name)
            assert release.wait(60), "the test never released the gate"
        return real(recording, roadmap, scene, rec_name, items, cfg, rows)

    monkeypatch.setattr(idx, "window_rows", gated)
    release.held = held
    return release


@pytest.fixture()
def story_root(tmp_path):
    return write_story_root(tmp_path / "root")


@pytest.fixture()
def gate(monkeypatch):
    release = hold_after_first(monkeypatch)
    yield release
    release.set()


def test_first_batch_opens_and_later_rows_never_change_the_loaded_scenario(
    story_root, gate, tmp_path, monkeypatch
):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    cat = Catalog([story_root], quick_windows=2, first_batch=1)
    dash = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    client = HeadlessClient(dash.port)
    try:
        app = dash.wait_for_new_app(set(), timeout_s=60)
        # The first recording's rows are out and a scenario of theirs is open, while the
        # build is held on the second recording: nothing is cached yet (no half index).
        wait_until(lambda: gate.held, what="the build to reach the second recording")
        first = cat.snapshot()
        assert first and not cat.ready and cat.first_batch_ready
        assert {e.recording for e in first} == {RECORDINGS[0]}
        shown = app.session.entry
        assert shown in first and shown.label in str(app.panels.scenarios.scenario.value)
        assert not list((tmp_path / "cache").glob("dashboard-index/*/criticality.csv"))
        options = list(app.panels.scenarios.scenario.options)
        gate.set()
        rows = cat.entries()
        assert {e.recording for e in rows} == set(RECORDINGS) and len(rows) > len(first)
        wait_until(lambda: len(app.panels.scenarios.scenario.options) == len(rows), what="the list")
        assert len(app.panels.scenarios.scenario.options) > len(options)  # the dropdown grew
        time.sleep(0.5)  # the follower's last refresh
        assert app.session.entry == shown  # ... and what is shown stayed
        assert shown.label in str(app.panels.scenarios.scenario.value)
        assert not app.panels.scenarios.progress.visible and app.errors == []
        # The finished index was written once, whole, and the next start reads it back.
        assert list((tmp_path / "cache").glob("dashboard-index/*/criticality.csv"))
        assert Catalog([story_root], quick_windows=2).entries() == rows
    finally:
        client.close()
        dash.stop()


def test_quick_rows_come_one_recording_at_a_time(story_root, monkeypatch, tmp_path):
    """The first rows need one recording loaded, not all of them."""
    from cobev.data import DataRoot

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = DataRoot(story_root)
    loaded: list[str] = []

    def load(scene, name):
        loaded.append(name)
        return root.load(scene, name)

    cfg = idx.quick_config(Catalog([root]).window, 0, max_windows=2)
    stream = idx.quick_rows(root, str(story_root), cfg, load=load)
    rows, frac = next(stream)
    assert loaded == [RECORDINGS[0]] and rows and 0 < frac < 1
    rest = list(stream)
    assert loaded == list(RECORDINGS) and rest[-1][1] == pytest.approx(1.0)
    fracs = [f for _, f in rest]
    assert fracs == sorted(fracs)
