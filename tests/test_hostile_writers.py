"""One writer per ``--out`` (issue 25): a second run into a folder another run is writing exits 2
at once with one line naming the folder and the other run's pid, touches nothing there, and the
first run's output is whole; the lock leaves no file behind and does not count as content.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_mining import _tiny_root

from cobev.cli.main import main

fcntl = pytest.importorskip("fcntl")  # the lock is POSIX flock; elsewhere runs go unlocked

IDENTIFY = ["identify", "--workers", "1", "--no-progress", "--max-windows", "3"]

#: Runs ``cobev.cli.main.main(argv)`` in a real process, paused inside ``mine`` (after its
#: checks, before it writes a row) until GATE/go exists; GATE/inside says it got there.
PAUSED_RUN = """
import sys, time, pathlib
from cobev.scenarios import mining
from cobev.cli.main import main
gate = pathlib.Path(sys.argv[1])
real = mining.mine
def paused(*args, **kwargs):
    (gate / "inside").write_text("")
    while not (gate / "go").exists():
        time.sleep(0.02)
    return real(*args, **kwargs)
mining.mine = paused
sys.exit(main(sys.argv[2:]))
"""


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _outputs(folder: Path) -> dict[str, bytes]:
    """The run's files without its manifest (which records the --out it was written to)."""
    return {k: v for k, v in _files(folder).items() if not k.startswith(".cobev-identify")}


@pytest.fixture
def root(tmp_path, make_recording, monkeypatch):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    return _tiny_root(tmp_path / "root", make_recording)


def test_second_identify_into_one_out_is_refused_and_the_first_is_whole(root, tmp_path, capsys):
    out, gate, solo = tmp_path / "out", tmp_path / "gate", tmp_path / "solo"
    gate.mkdir()
    argv = [*IDENTIFY, "--data", str(root), "--out", str(out)]
    first = subprocess.Popen([sys.executable, "-c", PAUSED_RUN, str(gate), *argv],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "COBEV_CACHE": str(tmp_path / "cache")})
    try:
        deadline = time.monotonic() + 120
        while not (gate / "inside").exists():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first run never started mining"
            time.sleep(0.05)
        before = _files(out)
        capsys.readouterr()
        rc = main(argv)  # the second run, while the first holds --out
        cap = capsys.readouterr()
        assert _files(out) == before  # it wrote nothing there
    finally:
        (gate / "go").write_text("")
        stdout, stderr = first.communicate(timeout=300)
    text = cap.out + cap.err
    assert "Traceback" not in text + stderr
    assert rc == 2, text
    assert text.splitlines() == [
        f"cobev identify: error: --out {out} is being written by another cobev run (pid "
        f"{first.pid}, cobev identify); wait for it to end or choose another --out"], text
    assert first.returncode == 0, stderr
    assert main([*IDENTIFY, "--data", str(root), "--out", str(solo)]) == 0
    assert _outputs(out) == _outputs(solo)  # the first run lost nothing
    assert not (out / ".cobev-lock").exists()
    assert main(argv) == 0  # the lock went with the first run: a rerun resumes as before


def _hold(out: Path, pid: int = 4242, command: str = "evaluate") -> int:
    """Hold ``out``'s lock as another cobev process would (an fd of this test)."""
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / ".cobev-lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.write(fd, f"{pid} cobev {command}\n".encode())
    return fd


def _argv(cmd: str, root: Path, out: Path) -> list[str]:
    return {
        "simulate": ["simulate", "--data", str(root), "--scene", "ROAD", "--frame", "30"],
        "identify": [*IDENTIFY, "--data", str(root)],
        "augment": ["augment", "--data", str(root), "--scene", "ROAD", "--frame0", "30",
                    "--target", "1"],
        "evaluate": ["evaluate", "--data", str(root), "--max-scenarios", "1",
                     "--augment-per-recording", "0", "--forecaster", "cv", "--quiet"],
        "train": ["train", "--data", str(root), "--synthetic-seeds", "0", "--epochs", "1",
                  "--scenarios-per-recording", "2", "--quiet"],
        "synth": ["synth", "--duration-s", "2", "--scenes", "SYN_Merge"],
    }[cmd] + ["--out", str(out)]


def _forced(cmd: str, root: Path, out: Path) -> list[str]:
    """As :func:`_argv`, with ``--force`` where the command has it, so that only the lock (not
    the lock file making --out non-empty) can stop it."""
    return _argv(cmd, root, out) + ([] if cmd == "synth" else ["--force"])


@pytest.mark.parametrize("cmd", ("simulate", "identify", "augment", "evaluate", "train", "synth"))
def test_every_writer_takes_the_lock(cmd, root, tmp_path, capsys):
    out = tmp_path / "out"
    fd = _hold(out)
    try:
        capsys.readouterr()
        rc = main(_forced(cmd, root, out))
        cap = capsys.readouterr()
        assert rc == 2, cap.out + cap.err
        assert cap.err.splitlines() == [
            f"cobev {cmd}: error: --out {out} is being written by another cobev run (pid 4242, "
            "cobev evaluate); wait for it to end or choose another --out"], cap.err
        assert sorted(p.name for p in out.iterdir()) == [".cobev-lock"]  # untouched
    finally:
        os.close(fd)


def test_a_killed_runs_lock_file_does_not_block_or_count(root, tmp_path, capsys):
    """A run killed with SIGKILL leaves an unlocked ``.cobev-lock``: the next run takes it over,
    an otherwise empty --out still counts as empty, and the file is gone afterwards."""
    out = tmp_path / "out"
    os.close(_hold(out, pid=99999999))  # closing the fd drops the lock, as a kill does
    assert main(_argv("simulate", root, out)) == 0
    assert not (out / ".cobev-lock").exists() and (out / "summary.json").is_file()


def test_a_refused_run_leaves_no_folder(root, tmp_path, capsys):
    """The lock creates --out (and its parents) before the command's own checks; a run refused
    by them takes those folders away again."""
    out = tmp_path / "a" / "b"
    argv = _argv("simulate", root, out)
    argv[argv.index("ROAD")] = "NOPE"
    assert main(argv) == 2
    assert "unknown scene 'NOPE'" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
