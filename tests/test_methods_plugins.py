"""Methods from outside the package (issue 22): the Decision contract, ``--method`` values, the
wrapper every outside row runs in, and the example third-party package installed with pip,
found through its ``cobev.methods`` entry point, scored by ``cobev evaluate`` (values worked out
here from the score tables) and offered as a dashboard mode."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cobev.pipeline import METHODS, MODE_LABELS, MODE_METHODS, MODES, Decision, PlanInputs
from cobev.pipeline.plugins import (
    MethodError,
    MethodSpec,
    MethodSpecError,
    load_spec,
    unregister_external,
)
from cobev.planning import ScoreTable

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "cobev-example-method"
SMALL = ["--scene", "SYN_Merge", "--max-scenarios", "2", "--stride-frames", "80",
         "--max-per-recording", "0", "--augment-per-recording", "2", "--forecaster", "truth",
         "--quiet"]


def _table(c: list[list[float]]) -> ScoreTable:
    C = np.asarray(c, np.float32)
    z = np.zeros(len(C), np.float32)
    return ScoreTable(C, z, z, z, z)


def _inputs(ego, supporters=(), key=("HAND", "000", 30, "1")) -> PlanInputs:
    n = ego.num_candidates
    return PlanInputs(ego, tuple(supporters), None, None, "more_concerned", np.arange(n),
                      np.random.default_rng(0), key=key, seed=0)


# ------------------------------------------------------------------------------ the contract
def test_decision_problem_names_what_is_wrong():
    ok = Decision(np.array([2, 0, 1]), (1,), 272, np.array([0.5, 0.1, 3.0]))
    assert ok.problem(3, 2) is None
    assert Decision(np.array([2, 0, 1]), (), 0).problem(3, 0) is None  # no scores: randTraj
    z = np.arange(3)
    for why, d, n_sup in (
        ("not a permutation of 0..2 (missing [2])", Decision(np.array([0, 1, 1]), (), 0), 0),
        ("shape (2,), not (3,)", Decision(np.array([0, 1]), (), 0), 0),
        ("holds float64 values", Decision(np.array([0.0, 1.0, 2.0]), (), 0), 0),
        ("links [2] out of range: 2 supporters (valid indices 0..1)", Decision(z, (2,), 0), 2),
        ("links [0] but the scenario has no supporter", Decision(z, (0,), 0), 0),
        ("name a supporter more than once", Decision(z, (1, 1), 0), 2),
        ("must be a sequence of supporter indices", Decision(z, (True,), 0), 2),
        ("bytes is negative (-4)", Decision(z, (), -4), 0),
        ("bytes must be an integer, got float", Decision(z, (), 4.0), 0),
        ("scores hold NaN", Decision(z, (), 0, np.array([1.0, np.nan, 0.0])), 0),
        ("scores must be None or (3,) numbers", Decision(z, (), 0, np.zeros(4)), 0),
    ):
        assert why in (d.problem(3, n_sup) or ""), why


def test_method_values_parse_and_refuse_by_name():
    s = MethodSpec.parse("pkg.sub:fn:my-planner+v2:1", folder="/x")
    assert (s.module, s.attr, s.name, s.n_com, s.folder) == ("pkg.sub", "fn", "my-planner+v2", 1,
                                                             "/x")
    s = MethodSpec.parse("pkg:Planner.decide")
    assert (s.attr, s.name, s.n_com) == ("Planner.decide", None, None)
    assert MethodSpec.parse("pkg:fn::2").name is None  # an empty NAME keeps the default
    for bad, why in (("pkg", "expected MODULE:ATTR"), ("a:b:c:d:e", "expected MODULE:ATTR"),
                     ("pkg/x:fn", "not a Python module name"), ("pkg:fn:a b", "holds characters"),
                     ("pkg:fn:x:4", "N_COM must be a whole number 0..3"),
                     ("pkg:fn:x:-1", "N_COM must be")):
        with pytest.raises(MethodSpecError, match=why) as err:
            MethodSpec.parse(bad)
        assert repr(bad) in str(err.value)  # the flag's value is named


# ------------------------------------------------------------------ registered from outside
@pytest.fixture
def user_module(tmp_path):
    """A user's module ``user_planners_<n>`` in a folder of its own (on sys.path only while
    the test runs); every outside row is unregistered afterwards."""
    name = f"user_planners_{os.getpid()}_{tmp_path.name.replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent('''
        import numpy as np
        from cobev.pipeline import Decision, Method

        def worst(x):
            """min over the agents given of min_t C; every one linked, 4 bytes per score."""
            s = np.min([t.min_score() for t in (x.ego, *x.supporters)], axis=0)
            links = tuple(range(len(x.supporters)))
            return Decision(np.argsort(-s, kind="stable"), links, 4 * len(s) * len(links), s)
        worst.n_com = 2

        def draws(x):
            return Decision(x.rng.permutation(x.ego.num_candidates), (), 0)

        def dup(x):
            return Decision(np.zeros(x.ego.num_candidates, dtype=int), (), 0)

        def boom(x):
            raise RuntimeError("no plan today")

        ROWS = [Method("worst-of", n, worst) for n in (1, 2)]
        NOT_A_METHOD = 3
    '''))
    sys.dont_write_bytecode, before = True, sys.dont_write_bytecode
    yield name, str(tmp_path)
    sys.dont_write_bytecode = before
    unregister_external()
    sys.modules.pop(name, None)
    while str(tmp_path) in sys.path:
        sys.path.remove(str(tmp_path))


def test_a_user_function_becomes_a_row_and_a_mode(user_module):
    mod, folder = user_module
    ego = _table([[5.0, 4.0], [3.0, 1.0], [2.0, 2.5]])  # min_t: 4, 1, 2
    s1 = _table([[5.0, 5.0], [5.0, 5.0], [-0.5, 5.0]])  # sees a danger on candidate 2: -0.5
    s2 = _table([[0.2, 5.0], [5.0, 5.0], [5.0, 5.0]])   # candidate 0: 0.2
    s3 = _table([[-9.0, -9.0]] * 3)                     # beyond n_com = 2: never read
    (row,) = load_spec(MethodSpec.parse(f"{mod}:worst", folder=folder))
    assert (row.name, row.n_com, row.key in METHODS) == ("worst", 2, True)
    assert row.source == f"--method '{mod}:worst'"
    d = row.decide(_inputs(ego, [s1, s2, s3]))
    # min over ego, s1, s2: candidate 0 -> 0.2, 1 -> 1.0, 2 -> -0.5: ranked 1, 0, 2.
    np.testing.assert_allclose(d.scores, [0.2, 1.0, -0.5])
    assert d.ranking.tolist() == [1, 0, 2] and d.links == (0, 1) and d.bytes == 4 * 3 * 2
    # ... and a dashboard mode: in MODES, labelled, keyed to the row.
    assert "worst" in MODES and MODE_LABELS["worst"] == f"worst ({mod})"
    assert MODE_METHODS["worst"](3) == ("worst", 2) == MODE_METHODS["worst"](0)
    # Loading the same value again (a worker repeating its parent) changes nothing.
    load_spec(MethodSpec.parse(f"{mod}:worst", folder=folder))
    assert list(METHODS).count(("worst", 2)) == 1 and MODES.count("worst") == 1
    unregister_external()
    assert ("worst", 2) not in METHODS and "worst" not in MODES and "worst" not in MODE_LABELS


def test_a_list_of_methods_gives_one_mode_over_its_rows(user_module):
    mod, folder = user_module
    rows = load_spec(MethodSpec.parse(f"{mod}:ROWS", folder=folder))
    assert [r.key for r in rows] == [("worst-of", 1), ("worst-of", 2)]
    # The mode takes the row with the most communicators the scenario's supporters fill.
    assert [MODE_METHODS["worst-of"](n) for n in (0, 1, 2, 3)] == [
        ("worst-of", 1), ("worst-of", 1), ("worst-of", 2), ("worst-of", 2)]
    ego = _table([[1.0], [2.0]])
    d = METHODS[("worst-of", 1)].decide(_inputs(ego, [_table([[3.0], [-1.0]]), _table([[-5.0],
                                                                                        [9.0]])]))
    assert d.ranking.tolist() == [0, 1] and d.links == (0,)  # the second supporter unseen


def test_outside_rows_draw_from_their_own_stream(user_module):
    mod, folder = user_module
    (row,) = load_spec(MethodSpec.parse(f"{mod}:draws:draws:0", folder=folder))
    ego = _table([[1.0]] * 16)
    a = row.decide(_inputs(ego))
    x = _inputs(ego)
    x.rng.random(5)  # whatever the built-in rows drew before does not move it
    b = row.decide(x)
    assert a.ranking.tolist() == b.ranking.tolist()
    assert a.ranking.tolist() != row.decide(_inputs(ego, key=("HAND", "000", 40, "1"))).ranking \
        .tolist()


def test_bad_values_and_bad_decisions_are_named(user_module):
    mod, folder = user_module
    for attr, why in (("missing", f"{mod} has no attribute 'missing'"),
                      ("NOT_A_METHOD", "is not a function")):
        with pytest.raises(MethodSpecError, match=why):
            load_spec(MethodSpec.parse(f"{mod}:{attr}", folder=folder))
    with pytest.raises(MethodSpecError, match="does not import: ModuleNotFoundError"):
        load_spec(MethodSpec.parse("no_such_module_for_cobev:fn", folder=folder))
    for name in ("ego", "ego+concern", "naive"):  # a row and two modes of the package
        with pytest.raises(MethodSpecError, match="is a built-in Table 1 row or dashboard mode"):
            load_spec(MethodSpec.parse(f"{mod}:worst:{name}", folder=folder))
    load_spec(MethodSpec.parse(f"{mod}:worst:mine", folder=folder))
    with pytest.raises(MethodSpecError, match="already registered by --method"):
        load_spec(MethodSpec.parse(f"{mod}:draws:mine:2", folder=folder))
    ego = _table([[1.0]] * 4)
    (dup,) = load_spec(MethodSpec.parse(f"{mod}:dup", folder=folder))
    with pytest.raises(MethodError, match=r"method 'dup' \(n_com 3, --method '.*:dup'\) returned "
                       r"an invalid Decision on HAND/000 frame0 30 ego 1: ranking is not a "
                       r"permutation of 0..3"):
        dup.decide(_inputs(ego))
    (boom,) = load_spec(MethodSpec.parse(f"{mod}:boom", folder=folder))
    with pytest.raises(MethodError, match="failed on HAND/000 frame0 30 ego 1: RuntimeError: "
                       "no plan today"):
        boom.decide(_inputs(ego))


def test_evaluate_refuses_an_invalid_decision_when_scored(user_module, tmp_path, capsys):
    from cobev.cli.main import main

    mod, folder = user_module
    out = tmp_path / "out"
    cwd = os.getcwd()
    os.chdir(folder)  # the current folder is searched for the module
    try:
        rc = main(["evaluate", *SMALL, "--no-plugins", "--method", f"{mod}:dup:broken",
                   "--out", str(out)])
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert rc == 2 and "method 'broken' (n_com 3" in err and "ranking is not a permutation" in err
    assert "SYN_Merge/000+aug-" in err  # the scenario
    assert not out.exists()  # nothing written


# ----------------------------------------------------- the example package, installed by pip
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The example distribution pip-installed into a folder (a copy of its source, so the
    build leaves nothing in the checkout), plus a broken distribution with three bad entry
    points; returns (site folder, environment with it on PYTHONPATH)."""
    tmp = tmp_path_factory.mktemp("plugin")
    src, site = tmp / "src", tmp / "site"
    shutil.copytree(EXAMPLE, src)
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                    "--no-index", "--quiet", "--target", str(site), str(src)], check=True,
                   capture_output=True, text=True)
    broken = site / "cobev_broken_plugin-0.1.dist-info"
    broken.mkdir()
    (broken / "METADATA").write_text("Metadata-Version: 2.1\nName: cobev-broken-plugin\n"
                                     "Version: 0.1\n")
    (broken / "entry_points.txt").write_text(
        "[cobev.methods]\nghost = no_such_module_xyz:run\nnotmethod = json:__doc__\n"
        "ego = cobev_example_method:pessimist\n")
    env = {**os.environ, "PYTHONPATH": str(site), "PYTHONDONTWRITEBYTECODE": "1"}
    return site, env


@pytest.fixture(scope="module")
def evaluated(installed, tmp_path_factory):
    """``cobev evaluate`` in a fresh interpreter that has the example installed, with one
    ``--method`` row more (the same function, first supporter only)."""
    _, env = installed
    out = tmp_path_factory.mktemp("eval") / "out"
    p = subprocess.run([sys.executable, "-m", "cobev.cli.main", "evaluate", *SMALL, "--method",
                        "cobev_example_method:pessimist:pessimist-1:1", "--out", str(out)],
                       env=env, capture_output=True, text=True, cwd=str(out.parent))
    assert p.returncode == 0, p.stderr
    return out, p.stderr


def _rows(out: Path) -> dict:
    with open(out / "table.csv", newline="") as fh:
        return {(r["method"], int(r["n_com"]), r["kind"]): r for r in csv.DictReader(fh)}


def test_broken_entry_points_are_named_and_skipped(evaluated):
    _, err = evaluated
    for ep, why in (("ghost = no_such_module_xyz:run", "does not load: ModuleNotFoundError"),
                    ("notmethod = json:__doc__", "is not a function"),
                    ("ego = cobev_example_method:pessimist", "is a built-in Table 1 row")):
        line = next(x for x in err.splitlines() if ep in x)
        assert line.startswith("cobev evaluate: warning: entry point ") and why in line
        assert "of cobev-broken-plugin 0.1" in line and line.endswith("skipped")
    assert "Traceback" not in err


def test_the_example_is_a_table1_row_with_the_values_worked_out_here(evaluated):
    """Each scenario's pessimistic ranking recomputed from the pipeline's score tables with
    numpy; top-k as the exact expectation over orders of tied scores, written out here."""
    from cobev.data import DataRoot, default_data_root
    from cobev.evaluation.scenario_set import load_scenario_set, replay_recording
    from cobev.pipeline import PipelineSettings, run_scenario

    out, _ = evaluated
    rows = _rows(out)
    meta = json.loads((out / "scenarios.json").read_text())
    assert [(m["name"], m["n_com"]) for m in meta["external_methods"]] == [
        ("pessimist", 3), ("pessimist-1", 1)]
    assert meta["external_methods"][0]["source"].startswith(
        "entry point pessimist = cobev_example_method:pessimist of cobev-example-method 0.1.0")
    settings = PipelineSettings(forecaster="truth", all_modes=False)
    root = DataRoot(default_data_root())
    frozen = load_scenario_set(out / "scenario_set.json")

    def expected_topk(colliding, scores, k):
        total, taken = 0.0, 0
        for v in np.unique(scores)[::-1]:  # groups of equal score, best first
            group = scores == v
            slots = min(max(k - taken, 0), int(group.sum()))
            total += slots * colliding[group].mean()
            taken += int(group.sum())
        return total / k

    got = {1: [], 3: []}
    for e in frozen.entries:
        if e.kind == "original":
            continue  # a twin's window as recorded: its own kind, not in "all"
        rec = root.load(e.scene, e.recording)
        (cs,) = replay_recording(rec, root.map(e.scene), [e], settings.sim, "set")
        r = run_scenario(cs.recording, None, cs.scenario, settings, methods=[("ego", 0)])
        if r.colliding.all():
            continue  # unavoidable: counted, never scored
        for n_com in got:
            sups = cs.scenario.comm[:n_com]
            scores = np.min([r.tables[a].min_score() for a in (cs.scenario.ego, *sups)], axis=0)
            got[n_com].append((expected_topk(r.colliding, scores, 1),
                               expected_topk(r.colliding, scores, 10), len(sups),
                               16 + 4 * 64 * len(sups) if sups else 0))
    assert got[3]
    for name, n_com in (("pessimist", 3), ("pessimist-1", 1)):
        row = rows[(name, n_com, "all")]
        top1, top10, links, nbytes = np.mean(got[n_com], axis=0)
        assert int(row["n_scenarios"]) == len(got[n_com])
        for col, want in (("top1", 100 * top1), ("top10", 100 * top10), ("links", links),
                          ("bytes", nbytes)):
            assert abs(float(row[col]) - want) <= 5e-5 + 1e-9, (name, col)
    assert float(rows[("pessimist-1", 1, "all")]["links"]) == 1.0  # one supporter at most


def test_the_example_is_a_dashboard_mode(installed):
    """After loading, the mode list the dashboard reads has the example, labelled with its
    distribution, and a dashboard pipeline run (every mode) decides it."""
    _, env = installed
    code = textwrap.dedent('''
        import json
        from cobev.pipeline.plugins import load_methods
        load_methods(quiet=True)
        from cobev.data import DataRoot, default_data_root
        from cobev.pipeline import MODE_LABELS, MODE_METHODS, MODES, PipelineSettings, run_scenario
        from cobev.scenarios.windows import WindowConfig, make_scenarios
        root = DataRoot(default_data_root())
        rec = root.load("SYN_Merge", "000")
        sc = next(s for s in make_scenarios(rec, WindowConfig(stride_frames=80)) if s.comm)
        r = run_scenario(rec, None, sc, PipelineSettings(forecaster="truth", mode="pessimist"))
        print(json.dumps({"modes": list(MODES), "label": MODE_LABELS["pessimist"],
                          "key": MODE_METHODS["pessimist"](2), "outcomes": sorted(r.outcomes),
                          "links": r.outcomes["pessimist"].links, "n_comm": len(sc.comm)}))
    ''')
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.splitlines()[-1])
    assert got["modes"] == ["ego", "naive", "selective", "uncertainty", "ego*", "brake", "pessimist"]
    assert got["label"] == "pessimist (cobev-example-method)" and got["key"] == ["pessimist", 3]
    assert "pessimist" in got["outcomes"] and got["links"] == got["n_comm"] > 0
