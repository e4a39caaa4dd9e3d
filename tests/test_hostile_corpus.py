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
from test_hostile_cases import CASES, EGO, FRAME0, SCENE, SHARED, build_base

COMMANDS = ("simulate", "identify", "augment", "evaluate", "serve")
RESULTS: dict[str, dict[str, str]] = {}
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
    """A command's output files, without its manifest and evaluate's timings file."""
    skip = ("scenarios.json",)
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and not p.name.startswith(".cobev-") and p.name not in skip}


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    """A sandbox folder (cwd and $COBEV_CACHE inside it) and the base root's outputs."""
    import torch

    from cobev_app import index as idx
    from cobev_app import server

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
    from cobev_app import index as idx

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
        assert "Traceback" not in text, where
        assert not [r for r in caplog.records if r.exc_info], where
        assert tree(box, skip=skip) == before, f"{where}\nwritten outside --out"
        assert tree(root, hashes=True) == root_before, f"{where}\nthe data root changed"
        if out.is_dir():
            assert not list(out.glob(".cobev-stage-*")), where
        if case.expect in ("valid", "encoded"):
            assert rc == 0, where
            if cmd == "serve":
                assert served["notices"] == [] and served["rows"] > 0, where
        elif cmd == "serve" and case.level == "recording":
            assert rc == 0, where
            bodies = [f"{t}: {b}" for t, b in served["notices"]]
            assert any(re.search(case.pattern, b) and "Skipped recording" in b for b in bodies), (
                f"{where}\n{bodies}")
        else:
            assert rc == 2, where
            errors = [ln for ln in text.splitlines() if f"cobev {cmd}: error:" in ln]
            assert len(errors) == 1 and re.search(case.pattern, errors[0]), where
            assert not out.exists() or not any(out.iterdir()), f"{where}\nhalf-written --out"
        if case.expect == "valid":
            got = served_index(root) if cmd == "serve" else outputs(out)
            if case.name == "base":
                sandbox["baseline"][cmd] = got
                assert got, where
            elif cmd in sandbox["baseline"]:
                assert got == sandbox["baseline"][cmd], f"{where}\noutputs differ from the base's"
        RESULTS[case.name][cmd] = outcome(case, cmd, rc, text, served)
    if case.expect == "encoded":
        sim = folder / "out-simulate"
        import json

        summary = json.loads((sim / "summary.json").read_text())
        assert summary["agents"]["../../escaped"]["scan"] == "%2E%2E%2F%2E%2E%2Fescaped.npz"
        assert (sim / "%2E%2E%2F%2E%2E%2Fescaped.npz").is_file()
        strays = [p for p in box.rglob("*escaped*") if not any(
            q.name.startswith("out-") for q in p.parents)]
        assert strays == []


def test_real_processes_match_in_process(tmp_path):
    """A few cases through the installed ``cobev`` command in a real process."""
    env = {**os.environ, "COBEV_CACHE": str(tmp_path / "cache")}
    byname = {c.name: c for c in CASES}
    for name, code in (("base", 0), ("nan-x", 2), ("track-id-path", 0), ("map-of-USA_Roundabout_SR", 2)):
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


def test_corpus_table():
    """Print the case -> outcome table (the issue's closing note) and its totals."""
    if not RESULTS:
        pytest.skip("no corpus case ran in this session")
    width = max(len(n) for n in RESULTS)
    lines = [f"| case | {' | '.join(COMMANDS)} |", "| --- |" + " --- |" * len(COMMANDS)]
    for name, row in RESULTS.items():
        lines.append(f"| {name:<{width}} | " + " | ".join(row.get(c, "-") for c in COMMANDS) + " |")
    runs = sum(len(r) for r in RESULTS.values())
    lines.append(f"\n{len(RESULTS)} cases, {runs} runs: 0 tracebacks, 0 writes outside --out, "
                 "0 roots changed, 0 silent wrong answers (asserted per run)")
    table = "\n".join(lines)
    print("\n" + table)
    if os.environ.get("COBEV_CORPUS_TABLE"):
        Path(os.environ["COBEV_CORPUS_TABLE"]).write_text(table + "\n")
