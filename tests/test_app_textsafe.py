"""Text from data never runs as markup: the escaping rules by hand, the source rule that every
markdown and HTML the dashboard sends goes through ``cobev_app.model.textsafe``, every message a
server sends for hostile names, and a real Chromium page on hostile names, a hostile track id
and a hostile ``table.md``.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import re
import time
from pathlib import Path

import pytest
from test_app_scene import TEST_SETTINGS, free_port, road_map, road_recording

from cobev.data.writer import write_map, write_recording
from cobev_app.model.catalog import Catalog, InMemorySource
from cobev_app.model.textsafe import html, markdown, md, untrusted_markdown, visible

APP = Path(__file__).resolve().parents[1] / "app"
#: Names that would run script, make a link, break a table or a line if rendered as markup.
SCENE = "<img src=x onerror=window.__pwned=1>**b**_[l](javascript:window.__pwned=2)\x07\u202e"
RECORDING = "<svg onload=window.__pwned=3>|x|`c`"
#: The issue's stored-script track id (59 characters, no comma).
SCRIPT_ID = '<iframe srcdoc="<img src=x onerror=top.name=top.location>">'
TABLE_MD = (
    "**Table 1** from a results folder\n\n"
    "| method | top-1 % |\n| --- | --- |\n"
    "| <img src=x onerror=window.__pwned=4> | [c](javascript:window.__pwned=5) |\n"
    "| ego | 31.3 |\n\n"
    "<script>window.__pwned=6</script> www.example.com http://example.com/x `code`\n"
)
#: What must never be in the page once the hostile data is drawn.
INJECTED_JS = """() => [...document.querySelectorAll(
    '[onerror], [onload], iframe, svg[onload], img[src="x"], a[href^="javascript"], '
    + 'a[href*="example.com"]')].map(e => e.outerHTML.slice(0, 200))"""


def test_md_escapes_every_markdown_and_html_character():
    assert md("P1") == "P1" and md("12") == "12"
    assert md("ego*") == "ego\\*"
    assert md("a_b") == "a\\_b"
    assert md("a|b") == "a\\|b"
    assert md("<b>&") == "&lt;b&gt;&amp;"
    assert md("[l](javascript:x)") == "\\[l\\]\\(javascript\\:x\\)"
    assert md("`c`") == "\\`c\\`"
    assert md("www.x") == "www\u2060\\.x" and md("a@b") == "a\u2060\\@b"
    assert md("a\nb\x07") == "a\u240ab\u2407"  # control pictures: LF, BEL
    assert md("x\u202ey") == "x\ufffdy"  # a bidi override shown, not obeyed


def test_html_escapes_content_and_attributes():
    assert html('<img src="x" onerror=\'y\'>&') == (
        "&lt;img src=&quot;x&quot; onerror=&#x27;y&#x27;&gt;&amp;")
    assert html("line\nbreak") == "line\u240abreak"


def test_markdown_guard_leaves_no_tag():
    assert markdown("**a** <= 30 m <img src=x>") == "**a** &lt;= 30 m &lt;img src=x>"
    assert "<" not in markdown("<<script>>")


def test_untrusted_markdown_keeps_tables_and_emphasis_only():
    out = untrusted_markdown(TABLE_MD)
    assert "| method | top-1 % |" in out and "| --- | --- |" in out and "**Table 1**" in out
    assert "<" not in out
    assert not re.search(r"(?<!\\)[\]`]", out)  # every ] and ` escaped: no link, no code
    # GFM links bare URLs even escaped: a word joiner (U+2060) breaks the pattern.
    assert "http\u2060\\:\\/\\/example\\.com" in out and "www\u2060\\.example\\.com" in out
    assert "&lt;img src\\=x onerror\\=window\\.__pwned\\=4&gt;" in out
    assert untrusted_markdown("a\x00b") == "a\u2400b"


def test_visible_replaces_only_controls_and_bidi():
    assert visible("PA1 Ünïcode 車") == "PA1 Ünïcode 車"
    assert visible("\x00\x1f\x7f\x85") == "\u2400\u241f\u2421\ufffd"


def _calls_and_content(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in ("add_markdown", "add_html"):
                yield node.lineno, node.func.attr
        if isinstance(node, (ast.Assign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Attribute) and t.attr == "content":
                    yield node.lineno, ".content ="


def test_every_markdown_and_html_goes_through_textsafe():
    """The dashboard adds and sets markdown / HTML only through ``cobev_app.model.textsafe``."""
    offenders = []
    for path in sorted(APP.rglob("*.py")):
        if path.name == "textsafe.py":
            continue
        for line, what in _calls_and_content(ast.parse(path.read_text())):
            offenders.append(f"{path.relative_to(APP)}:{line} {what}")
    assert offenders == []
    # The rule sees what it claims to see (a file that breaks it is caught).
    bad = ast.parse("h = gui.add_markdown(x)\nh.content = y\ng.add_html(z)\n")
    assert sorted(w for _, w in _calls_and_content(bad)) == [".content =", "add_html", "add_markdown"]


def hostile_source() -> InMemorySource:
    """The two-lane road with a scene and recording name full of markup."""
    rec = dataclasses.replace(road_recording(), scene=SCENE, name=RECORDING)
    rm = dataclasses.replace(road_map(), name=SCENE)
    return InMemorySource({SCENE: (rm, {RECORDING: rec})}, name="hostile")


def script_id_root(tmp_path: Path) -> Path:
    """A data root on disk whose one recording gives a track the issue's script id."""
    root = tmp_path / "root"
    rec = road_recording()
    write_map(road_map(), root / "maps" / f"{rec.scene}.osm_xy")
    write_recording(rec, root)
    (path,) = (root / "recorded_trackfiles").rglob("vehicle_tracks_*.csv")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:]:
        if r[0] == "2":
            r[0] = SCRIPT_ID
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return root


def hostile_catalog(tmp_path: Path) -> Catalog:
    results = tmp_path / "results"
    results.mkdir()
    (results / "table.md").write_text(TABLE_MD)
    return Catalog([hostile_source(), script_id_root(tmp_path)], results=[results])


def test_a_track_id_with_markup_is_refused_at_load(tmp_path):
    from cobev.data import DataError, DataRoot

    root = script_id_root(tmp_path)
    src = DataRoot(root)
    (scene,) = src.scenes()
    with pytest.raises(DataError, match=r"vehicle_tracks_000\.csv, line \d+, column 'track_id': "
                                         r"track id '<iframe srcdoc=.*characters other than"):
        src.load(scene, src.recordings(scene)[0])
    ids = road_recording().track_ids.astype(object)
    ids[0] = "<b>"
    with pytest.raises(ValueError, match="track id '<b>' holds characters other than"):
        dataclasses.replace(road_recording(), track_ids=ids)


def test_every_message_for_hostile_names_is_text(tmp_path, monkeypatch):
    """Through a real websocket: every markdown holds no tag, every HTML snippet no element or
    attribute from data, and the names arrive escaped."""
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    d = Dashboard(hostile_catalog(tmp_path), port=free_port(), settings=TEST_SETTINGS)
    c = None
    try:
        c = HeadlessClient(d.port)
        (app,) = d.wait_for_clients(1, timeout_s=120)
        assert app.session.entry.scene == SCENE
        app.on_story_step(3)  # every step's words once: the last one names links and plans
        for i in range(3):
            app.on_story_step(i)
        time.sleep(1.0)
        kind = {r.name: r.type for r in c.received if r.type.startswith("Gui")
                and r.type != "GuiUpdateMessage"}
        texts = [(kind.get(r.name, ""), r.content) for r in list(c.received) if r.content]
        md_texts = [t for k, t in texts if "Markdown" in k]
        html_texts = [t for k, t in texts if "Html" in k]
        assert md_texts and html_texts
        for t in md_texts:
            assert "<" not in t, t
        for t in html_texts:
            for bad in ("onerror", "onload", "<img", "<svg", "<iframe", "javascript:"):
                assert bad not in t, t
        assert any(md(SCENE) in t for t in md_texts)
        assert any("Skipped recording" in title and "characters other than" in body
                   for title, body in d.notices)
    finally:
        if c is not None:
            c.close()
        d.stop()


@pytest.mark.browser
def test_nothing_from_data_runs_in_a_real_browser(tmp_path, monkeypatch):
    """Chromium on hostile names, a hostile track id and a hostile ``table.md``: no script
    runs, no element or link from data exists, and every name reads as the text it is."""
    from test_browser import CHROMIUM, node_js

    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import launch_chromium

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    d = Dashboard(hostile_catalog(tmp_path), port=free_port(), settings=TEST_SETTINGS)
    try:
        with sync_api.sync_playwright() as p:
            browser, page = launch_chromium(p)
            try:
                known = set(d.apps)
                page.goto(f"http://127.0.0.1:{d.port}/")
                page.wait_for_function(node_js("/candidates/all"), timeout=90_000)
                app = d.wait_for_new_app(known, timeout_s=60)
                shown = visible(SCENE)
                page.get_by_text(shown, exact=False).first.wait_for(timeout=60_000)
                page.get_by_text("characters other than").first.wait_for(timeout=60_000)
                app.on_story_step(3)
                page.get_by_text("4 Fused plan.").first.wait_for(timeout=60_000)
                text = page.inner_text("body")
                assert shown in text and RECORDING in text
                assert "track id '<iframe srcdoc=" in text  # the notice quotes it as text
                page.get_by_role("tab", name="Paper").click()
                page.get_by_text("<img src=x onerror=window.__pwned=4>").wait_for(timeout=30_000)
                paper = page.inner_text("body")
                assert "[c](javascript:window.__pwned=5)" in paper
                assert "<script>window.__pwned=6</script>" in paper
                time.sleep(1.0)
                assert page.evaluate("() => window.__pwned") is None
                assert page.evaluate("() => window.top.name") == ""
                assert page.evaluate(INJECTED_JS) == [], page.evaluate(INJECTED_JS)
                assert app.errors == []
            finally:
                browser.close()
    finally:
        d.stop()
