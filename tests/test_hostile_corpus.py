"""The hostile corpus (``test_hostile_cases.CASES``) through every subcommand.

Each case's root is built at test time from the real INTERACTION files and goes through
``simulate``, ``identify``, ``augment``, ``evaluate`` and ``serve`` in-process
(``cobev.cli.main.main`` with captured output; a few cases also as real processes). Asserted for
every run: no traceback; the exit code (0 for the valid variants, 2 for the others, except that
``serve`` starts on a root whose recording is bad and skips it with a notification naming it);
the message names the file and its line, column or field (the case's pattern); nothing written
outside ``--out`` (the whole sandbox is compared before and after, the cache dir included
except for ``serve``'s own index cache); the data root unchanged, byte for byte; the valid
variants' outputs byte-identical to the base's. The last test prints the case -> outcome table
(``COBEV_CORPUS_TABLE=path`` also writes it there).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_hostile_cases import CASES, DOTTED_ID, EGO, FRAME0, SCENE, SHARED, build_base

COMMANDS = ("simulate", "identify", "augment", "evaluate", "serve")
RESULTS: dict[str, dict[str, dict]] = {}
pytestmark = pytest.mark.skipif(not SHARED.is_dir(), reason="real INTERACTION files not found")


def argv(cmd: str, root: Path, out: Path) -> list[str]:
    extra = {
        "simulate": ["--scene", SCENE, "--frame", str(FRAME0)],
        "identify": ["--max-windows", "2", "--workers", "1", "--no-progress"],
        "augment": ["--scene", SCENE, "--frame0", str(FRAME0), "--target", EGO],
        "evaluate": ["--max-scenarios", "1", "--augment-per-recording", "0", "--quiet"],
        "serve": ["--port", "0"],
    }[cmd]
    return [cmd, "--data", str(root), *extra] + ([] if cmd == "serve" else ["--out", str(out)])


def tree(path: Path, hashes: bool = False, skip: tuple[Path, ...] = ()) -> dict:
    """{relative path: (mode, size[, sha256])} of everything under ``path`` (links not followed)."""
    out = {}
    if not os.path.lexists(path):
        return out
    for dirpath, dirs, files in os.walk(path, followlinks=False):
        d = Path(dirpath)
        dirs[:] = [x for x in dirs if d / x not in skip]
        for name in dirs + files:
            p = d / name
            st = p.lstat()
            entry = (st.st_mode, st.st_size)
            if hashes and p.is_file() and not p.is_symlink():
                entry += (hashlib.sha256(p.read_bytes()).hexdigest(),)
            out[str(p.relative_to(path))] = entry
    return out


def outputs(out: Path) -> dict[str, bytes]:
    """A command's output files, without its manifest, evaluate's timings file and its
    scenario set (which records the digests of the input files: a re-encoded root is other
    files, by design)."""
    skip = ("scenarios.json", "scenario_set.json")
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and not p.name.startswith(".cobev-") and p.name not in skip}


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    """A sandbox folder (cwd and $COBEV_CACHE inside it) and the base root's outputs."""
    import torch

    from cobev_app import server
    from cobev_app.model import index as idx

    torch.set_num_threads(1)
    box = tmp_path_factory.mktemp("corpus")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COBEV_CACHE", str(box / "cache"))
        mp.chdir(box)
        mp.setattr(idx, "QUICK_WINDOWS", 1)
        mp.setattr(server, "_block", _wait_for_index)
        yield {"box": box, "baseline": {}}


SERVED: list = []


def _wait_for_index(dash) -> None:
    """Stands in for serve's wait-for-Ctrl-C: waits for the background index, keeps what the
    browsers were told."""
    dash.index_thread.join(timeout=300)
    SERVED.append({"notices": list(dash.notices), "rows": len(dash.catalog.snapshot()),
                   "roots": dash.roots})


def run(cmd: str, root: Path, out: Path, capsys) -> tuple[int, str, dict | None]:
    from cobev.cli.main import main

    capsys.readouterr()
    SERVED.clear()
    rc = main(argv(cmd, root, out))
    cap = capsys.readouterr()
    return rc, cap.out + cap.err, (SERVED[-1] if SERVED else None)


def served_index(root: Path) -> bytes:
    from cobev.scenarios.windows import WindowConfig
    from cobev_app.model import index as idx

    cfg = idx.quick_config(WindowConfig(), 0, idx.QUICK_WINDOWS)
    return (idx.quick_index_dir(root, cfg) / "criticality.csv").read_bytes()


def outcome(case, cmd: str, rc: int, text: str, served) -> str:
    if rc == 0 and served and served["notices"]:
        return "skipped+notified"
    if rc == 0:
        return {"valid": "ok =", "encoded": "ok (encoded)"}.get(case.expect, "ok")
    m = re.search(r"(\w+\.(?:csv|osm_xy)|root|maps)(?:, line (\d+))?(?:, column '([^']*)')?:", text)
    where = " ".join(x for x in (m.group(1), m.group(2) and f"l{m.group(2)}",
                                 m.group(3) and f"'{m.group(3)}'") if x) if m else "?"
    return f"exit {rc}: {where}"


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case_through_every_subcommand(case, sandbox, capsys, caplog):
    box = sandbox["box"]
    folder = box / case.name
    root = build_base(folder / "root")
    case.edit(root)
    root_before = tree(root, hashes=True)
    RESULTS[case.name] = {}
    for cmd in COMMANDS:
        out = folder / f"out-{cmd}"
        skip = (out,) + ((box / "cache",) if cmd == "serve" else ())
        before = tree(box, skip=skip)
        caplog.clear()
        rc, text, served = run(cmd, root, out, capsys)
        where = f"{case.name} / {cmd}: rc {rc}\n{text[-3000:]}"
        # What this run did, recorded before anything is asserted, so that test_corpus_table
        # computes its figures from every run (a failed run has no "outcome").
        expected = 0 if case.expect in ("valid", "encoded") or (
            cmd == "serve" and case.level == "recording") else 2
        errors = [ln for ln in text.splitlines() if f"cobev {cmd}: error:" in ln]
        facts = RESULTS[case.name][cmd] = {
            "rc": rc, "expected": expected,
            "traceback": "Traceback" in text or any(r.exc_info for r in caplog.records),
            "outside": tree(box, skip=skip) != before,
            "input_changed": tree(root, hashes=True) != root_before,
            "half_written": bool(out.is_dir() and list(out.glob(".cobev-stage-*"))) or (
                expected == 2 and out.exists() and any(out.iterdir())),
            "clean_error": rc == 2 and len(errors) == 1 and bool(re.search(case.pattern, errors[0])),
            "wrong_answer": rc == 0 and expected != 0,  # exit 0 on a bad case
            "outcome": None,
        }
        assert "Traceback" not in text, where
        assert not [r for r in caplog.records if r.exc_info], where
        assert not facts["outside"], f"{where}\nwritten outside --out"
        assert not facts["input_changed"], f"{where}\nthe data root changed"
        if out.is_dir():
            assert not list(out.glob(".cobev-stage-*")), where
        if case.expect in ("valid", "encoded"):
            assert rc == 0, where
            if cmd == "serve":
                facts["wrong_answer"] |= not (served["notices"] == [] and served["rows"] > 0)
                assert served["notices"] == [] and served["rows"] > 0, where
        elif cmd == "serve" and case.level == "recording":
            assert rc == 0, where
            bodies = [f"{t}: {b}" for t, b in served["notices"]]
            told = any(re.search(case.pattern, b) and "Skipped recording" in b for b in bodies)
            facts["wrong_answer"] |= not told
            assert told, f"{where}\n{bodies}"
        else:
            assert rc == 2, where
            assert facts["clean_error"], where
            assert not out.exists() or not any(out.iterdir()), f"{where}\nhalf-written --out"
        if case.expect == "valid":
            got = served_index(root) if cmd == "serve" else outputs(out)
            if case.name == "base":
                sandbox["baseline"][cmd] = got
                facts["wrong_answer"] |= not got
                assert got, where
            elif cmd in sandbox["baseline"]:
                facts["wrong_answer"] |= got != sandbox["baseline"][cmd]
                assert got == sandbox["baseline"][cmd], f"{where}\noutputs differ from the base's"
        facts["outcome"] = outcome(case, cmd, rc, text, served)
    if case.expect == "encoded":
        import json

        from cobev.data.names import file_name

        sim = folder / "out-simulate"
        summary = json.loads((sim / "summary.json").read_text())
        name = f"{file_name(DOTTED_ID)}.npz"
        assert summary["agents"][DOTTED_ID]["scan"] == name
        assert (sim / name).is_file()


def test_real_processes_match_in_process(tmp_path):
    """A few cases through the installed ``cobev`` command in a real process."""
    env = {**os.environ, "COBEV_CACHE": str(tmp_path / "cache")}
    byname = {c.name: c for c in CASES}
    for name, code in (("base", 0), ("nan-x", 2), ("track-id-path", 2), ("map-of-USA_Roundabout_SR", 2)):
        root = build_base(tmp_path / name / "root")
        byname[name].edit(root)
        out = tmp_path / name / "out"
        proc = subprocess.run([sys.executable, "-m", "cobev.cli.main", *argv("simulate", root, out)],
                              capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
        assert proc.returncode == code, proc.stderr
        assert "Traceback" not in proc.stderr + proc.stdout
        if code == 2:
            assert re.search(byname[name].pattern, proc.stderr), proc.stderr
    shutil.rmtree(tmp_path / "cache", ignore_errors=True)


def corpus_figures(results: dict[str, dict[str, dict]]) -> dict[str, int]:
    """The corpus figures, counted from the recorded runs (``RESULTS``)."""
    runs = [f for row in results.values() for f in row.values()]
    return {
        "cases": len(results),
        "runs": len(runs),
        "clean errors": sum(f["expected"] == 2 and f["clean_error"] for f in runs),
        "correct results": sum(f["expected"] == 0 and f["rc"] == 0 and not f["wrong_answer"]
                               for f in runs),
        "tracebacks": sum(bool(f["traceback"]) for f in runs),
        "wrong exit codes": sum(f["rc"] != f["expected"] for f in runs),
        "silent wrong answers": sum(bool(f["wrong_answer"]) for f in runs),
        "writes outside --out": sum(bool(f["outside"]) for f in runs),
        "inputs changed": sum(bool(f["input_changed"]) for f in runs),
        "half-written --out": sum(bool(f["half_written"]) for f in runs),
        "unfinished runs": sum(f["outcome"] is None for f in runs)
        + sum(len(COMMANDS) - len(row) for row in results.values()),
    }


#: Figures that must be zero (test_corpus_table asserts them).
MUST_BE_ZERO = ("tracebacks", "wrong exit codes", "silent wrong answers", "writes outside --out",
                "inputs changed", "half-written --out", "unfinished runs")


def test_corpus_table():
    """Print the case -> outcome table (the issue's closing note) with its figures, counted
    from the recorded runs, and assert them: no traceback, no wrong exit code, no silent wrong
    answer, nothing written outside --out, no input changed, every run a clean error or a
    correct result."""
    if not RESULTS:
        pytest.skip("no corpus case ran in this session")
    width = max(len(n) for n in RESULTS)
    lines = [f"| case | {' | '.join(COMMANDS)} |", "| --- |" + " --- |" * len(COMMANDS)]
    for name, row in RESULTS.items():
        cells = [(row[c]["outcome"] or "FAILED") if c in row else "-" for c in COMMANDS]
        lines.append(f"| {name:<{width}} | " + " | ".join(cells) + " |")
    fig = corpus_figures(RESULTS)
    lines.append("\n" + ", ".join(f"{v} {k}" for k, v in fig.items()))
    table = "\n".join(lines)
    print("\n" + table)
    if os.environ.get("COBEV_CORPUS_TABLE"):
        Path(os.environ["COBEV_CORPUS_TABLE"]).write_text(table + "\n")
    bad = {k: fig[k] for k in MUST_BE_ZERO if fig[k]}
    assert not bad, f"{bad}\n{table}"
    assert fig["clean errors"] + fig["correct results"] == fig["runs"], table
