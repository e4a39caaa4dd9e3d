"""`cobev evaluate` at scale: identical outputs in-process, on a process pool and on Ray; tables per
location; and the dashboard lists exactly the scenarios it scored, with the same twins."""

from __future__ import annotations

import pytest

from cobev.data import DataRoot, default_data_root
from cobev.evaluation import CollectConfig
from cobev.evaluation.run import run_evaluation
from cobev.pipeline import PipelineSettings

SETTINGS = PipelineSettings(forecaster="truth", all_modes=False)
CCFG = CollectConfig(stride_frames=80, max_per_recording=2, augment_per_recording=2, seed=0)
SCENES = ["SYN_Merge", "SYN_Roundabout"]


def _run(out, **kw):
    root = DataRoot(default_data_root())
    run_evaluation(root, SCENES, SETTINGS, CCFG, out, progress=False, max_per_location=2, **kw)
    return {p.relative_to(out).as_posix(): p.read_bytes()
            for p in sorted(out.rglob("*")) if p.suffix in (".csv", ".md")}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return out, _run(out)


def test_tables_per_location_and_pooled(serial):
    out, files = serial
    assert {"table.csv", "figure4.csv", "criticality.csv", "SYN_Merge/table.csv",
            "SYN_Roundabout/table.csv"} <= set(files)
    rows = files["criticality.csv"].decode().splitlines()[1:]
    assert 0 < len(rows) <= 2 * 2  # at most 2 scenarios per location
    fig4 = files["figure4.csv"].decode().splitlines()
    assert [r.split(",")[0] for r in fig4[1:]] == [*SCENES, "pooled"]
    pooled = fig4[-1].split(",")
    assert int(pooled[1]) == sum(int(r.split(",")[1]) for r in fig4[1:-1])  # windows add up
    # Table 1 has one row set per kind of scenario; ``all`` holds every scored one.
    import csv
    import io

    from cobev.evaluation.table1 import KINDS

    table = list(csv.DictReader(io.StringIO(files["table.csv"].decode())))
    kinds = {r["kind"] for r in table}
    assert "all" in kinds and kinds <= set(KINDS)
    every = {r["method"]: r for r in table if r["kind"] == "all"}
    assert int(every["ego"]["n_scenarios"]) + int(every["ego"]["n_unavoidable"]) == len(rows)
    assert every["ego+concern+uncertainty"]["best_control"] in ("ego", "ego+uncertainty",
                                                                 "ego+caution")
    assert "## all: " in files["table.md"].decode()


@pytest.mark.slow
def test_a_process_pool_gives_identical_outputs(serial, tmp_path):
    _, ref = serial
    assert _run(tmp_path / "pool", workers=2) == ref


@pytest.mark.slow
def test_ray_gives_identical_outputs(serial, tmp_path):
    _, ref = serial
    pytest.importorskip("ray")
    assert _run(tmp_path / "ray", workers=2, engine="ray") == ref


def test_the_dashboard_lists_exactly_the_scored_scenarios_with_the_same_twins(serial):
    from cobev.scenarios import apply_augmentation
    from cobev.scenarios.identify import identify
    from cobev.scenarios.windows import WindowConfig, make_scenario
    from cobev_app.model.catalog import Catalog

    out, files = serial
    scored = []
    for line in files["criticality.csv"].decode().splitlines()[1:]:
        scene, rec, f0, ego, aug, _, _, _, n_unseen, _, _ = line.split(",")
        scored.append((scene, rec, int(f0), ego, aug == "1", int(n_unseen)))
    cat = Catalog([default_data_root()], results=[out])
    listed = [(e.scene, e.recording, e.frame0, e.ego_id, e.augmented, e.n_collide_unseen)
              for e in cat.entries()]
    assert sorted(listed) == sorted(scored)
    twins = [e for e in cat.entries() if e.twin]
    assert twins
    for e in twins:
        aug = cat.twin(e)
        rec = apply_augmentation(cat.load(e.source, e.scene, e.recording), aug)
        sc = make_scenario(rec, e.frame0, rec.index_of(e.ego_id), WindowConfig(), 0)
        assert identify(rec, sc).n_collide_unseen == e.n_collide_unseen
