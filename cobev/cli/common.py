"""Options and helpers shared by the subcommands: ``--data`` (a root or an exported zip) and the
one ``--out`` / ``--force`` rule every writer follows.

The rule:

- ``--out`` may not be an input (a data root or zip), contain one, or lie inside an input's
  data folders (``maps/``, ``recorded_trackfiles/``, ``train/``, ``val/``).
- A non-empty ``--out`` is refused without ``--force`` (``cobev identify`` resumes its own
  output when the inputs' fingerprint matches, see :mod:`cobev.scenarios.mining`).
- Each command records what it wrote in ``DIR/.cobev-<command>.json``. With ``--force`` the new
  files replace the old ones and the files of the previous run of the same command that the
  new run does not write are removed, so nothing stale remains; files the command never wrote
  are left alone.
- The new files are written into a staging folder inside ``--out`` and renamed into place only
  once all of them are complete (:class:`Staged`): a failure (a full disk, Ctrl-C) leaves the old
  state.
- One writer per ``--out``: every command holds an exclusive lock on ``DIR/.cobev-lock``
  (:class:`OutLock`, taken by :func:`cobev.cli.main.main`) for its whole run, so a second run into
  the same folder, from this machine or any sharing its file system's locks, is refused (exit
  2) instead of interleaving with the first and losing rows. The lock file is removed when the
  run ends, and a ``--out`` the run created is removed again when it fails leaving it empty.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: runs into one --out are not serialised
    fcntl = None

#: Data folders of a root, which no output may be written into.
DATA_FOLDERS = ("maps", "recorded_trackfiles", "train", "val")
#: The lock file a running command holds in its ``--out`` (:class:`OutLock`).
LOCK_NAME = ".cobev-lock"


def add_data_option(parser: argparse.ArgumentParser, multiple: bool = False) -> None:
    """``--data ROOT``: an INTERACTION-format data root or an exported scenario zip (default: the
    built-in synthetic root)."""
    parser.add_argument(
        "--data",
        type=Path,
        action="append" if multiple else "store",
        default=None,
        metavar="ROOT",
        help=(
            "INTERACTION-format data root (v1.0 'recorded_trackfiles' + 'maps', or v1.2 "
            "'train|val' + 'maps'), or a scenario .zip exported by the dashboard; default: the "
            "built-in synthetic root, generated on first use"
            + (" (repeatable)" if multiple else "")
        ),
    )


def resolve_data(path: Path | None) -> Path:
    """The data root folder for ``--data``: the folder itself, a zip's root unpacked into the
    cache (:func:`cobev.data.archive.unpack_root`), or the built-in synthetic root."""
    from cobev.data.archive import is_zip_root, unpack_root
    from cobev.data.root import default_data_root

    if path is None:
        return default_data_root()
    return unpack_root(path) if is_zip_root(path) else Path(path)


def open_root(path: Path | None):
    """The DataRoot at ``path`` (a folder or an exported zip), or the built-in synthetic root.

    Raises:
        DataError: not a root, or a root without scenes.
    """
    from cobev.data.root import DataRoot

    root = DataRoot(resolve_data(path))
    root.require_scenes()
    return root


def input_paths(args: argparse.Namespace) -> list[Path]:
    """The data inputs a command reads (``--data``, or the synthetic root's folder)."""
    from cobev.data.root import synthetic_cache_dir

    data = getattr(args, "data", None)
    if data is None:
        return [synthetic_cache_dir()]
    return [Path(p) for p in (data if isinstance(data, list) else [data])]


def check_out_vs_inputs(out: Path, inputs: list[Path]) -> None:
    """Refuse an ``--out`` that is an input, contains one, or lies in an input's data folders."""
    o = Path(out).resolve()
    for inp in inputs:
        i = Path(inp).resolve()
        if o == i or o in i.parents:
            raise ValueError(f"--out {out} is or contains the input {inp}; write elsewhere")
        if i.is_dir() and any(o == i / d or (i / d) in o.parents for d in DATA_FOLDERS):
            raise ValueError(f"--out {out} lies inside the data folders of the input {inp}; "
                             "write elsewhere")


def manifest_path(out: Path, command: str) -> Path:
    return Path(out) / f".cobev-{command}.json"


def read_manifest(out: Path, command: str) -> dict | None:
    """The record of an earlier run of ``command`` in ``out`` (None if absent or unreadable)."""
    p = manifest_path(out, command)
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_json_atomic(path: Path, data: object) -> None:
    """Write JSON to a temporary file beside ``path`` and rename it into place."""
    fd, tmp = tempfile.mkstemp(dir=Path(path).parent, prefix=f".{Path(path).name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def out_entries(out: Path) -> list[Path]:
    """What ``out`` holds, less this package's bookkeeping of a run in progress or interrupted
    (staging folders ``.cobev-stage-*`` and the lock file :data:`LOCK_NAME`)."""
    return [p for p in Path(out).iterdir()
            if not p.name.startswith(".cobev-stage-") and p.name != LOCK_NAME]


class OutBusy(FileExistsError):
    """Another cobev run holds the lock of this ``--out``."""


class OutLock:
    """An exclusive lock on an ``--out`` folder, held for one command's whole run.

    Usage::

        with OutLock(args.out, "identify") as lock:
            ...
            lock.succeeded = True

    Entering creates ``out`` if missing (remembering which folders it created), creates
    ``out/.cobev-lock`` and takes ``fcntl.flock(LOCK_EX | LOCK_NB)`` on it, then writes this
    process's pid and command into it. A lock held elsewhere raises :class:`OutBusy` naming the
    folder and the holder's pid at once, never waiting and never touching ``out``. Leaving the
    block (also on an error or Ctrl-C) deletes the lock file while still holding the lock,
    unlocks it and, unless ``succeeded`` was set, removes the folders it created if they are
    empty again, so a refused run leaves no trace. A run that finds the lock file replaced
    after it locked it (the holder deleted it on finishing) locks the new one instead, so two
    runs can never both hold a lock on the same folder.

    The kernel drops a ``flock`` when its holder dies, so a killed run leaves at most a stale,
    unlocked ``.cobev-lock`` that the next run takes over (:func:`out_entries` ignores it).
    Without ``fcntl`` (not POSIX), or on a file system without ``flock``, the run goes on
    unlocked (with a warning in the second case). When ``out`` cannot be created or is not a
    folder, nothing is locked and the command reports that in its own words.
    """

    def __init__(self, out: Path, command: str) -> None:
        self.out = Path(out)
        self.command = command
        self.fd: int | None = None
        self.created: list[Path] = []
        self.succeeded = False

    @property
    def path(self) -> Path:
        return self.out / LOCK_NAME

    def __enter__(self) -> OutLock:
        if fcntl is None:
            return self
        for _ in range(20):  # a holder finishing may delete the file between open and flock
            if not self._mkdirs():
                return self
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0),
                             0o644)
            except FileNotFoundError:  # the folder went away meanwhile: create it again
                continue
            except OSError:
                return self  # unwritable: the command's own write fails and says so
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                self._rmdirs()
                raise OutBusy(f"--out {self.out} is being written by another cobev run"
                              f"{holder}; wait for it to end or choose another --out") from None
            except OSError as exc:  # ENOLCK, EOPNOTSUPP: a file system without flock
                os.close(fd)
                self._unlink()
                warnings.warn(f"--out {self.out}: cannot lock it ({exc.strerror or exc}); "
                              "another run writing there at the same time would not be "
                              "refused", RuntimeWarning, stacklevel=2)
                return self
            if self._same_file(fd):
                self.fd = fd
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} cobev {self.command}\n".encode())
                return self
            os.close(fd)  # locked a file its holder had just deleted: take the new one
        self._rmdirs()
        raise OutBusy(f"--out {self.out}: could not take its lock ({self.path.name}); "
                      "another cobev run keeps starting and ending there")

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            try:
                self._unlink()
            finally:
                fcntl.flock(self.fd, fcntl.LOCK_UN)
                os.close(self.fd)
                self.fd = None
        if not self.succeeded:
            self._rmdirs()

    def _mkdirs(self) -> bool:
        """Create ``out`` and its missing parents; False when it cannot be a folder."""
        missing = []
        p = self.out
        while not os.path.lexists(p) and p != p.parent:
            missing.append(p)
            p = p.parent
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError:
            return False
        self.created += [m for m in reversed(missing) if m not in self.created]
        return self.out.is_dir()

    def _rmdirs(self) -> None:
        for d in reversed(self.created):
            try:
                d.rmdir()
            except OSError:  # not empty (or gone): left as it is
                break
        self.created = []

    def _unlink(self) -> None:
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def _same_file(self, fd: int) -> bool:
        try:
            a, b = os.fstat(fd), os.stat(self.path)
        except OSError:
            return False
        return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)

    @staticmethod
    def _holder(fd: int) -> str:
        try:
            text = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
        except OSError:
            return ""
        if text and text[0].isdigit():
            return f" (pid {text[0]}{', ' + ' '.join(text[1:3]) if len(text) > 1 else ''})"
        return ""


def prepare_out_dir(
    out: Path, force: bool, command: str | None = None, inputs: list[Path] = ()
) -> Path:
    """Create ``out``; refuse a non-empty one unless ``force`` (and any ``inputs`` clash).

    Hidden staging folders of an interrupted run (``.cobev-stage-*``) do not count.
    """
    out = Path(out)
    check_out_vs_inputs(out, list(inputs))
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a directory")
    if out.exists() and not force:
        if out_entries(out):
            earlier = command is not None and read_manifest(out, command) is not None
            what = f" (it holds an earlier `cobev {command}` output)" if earlier else ""
            raise FileExistsError(f"--out {out} is not empty{what}; pass --force to replace "
                                  f"what `cobev {command or 'this command'}` writes there")
    out.mkdir(parents=True, exist_ok=True)
    return out


class Staged:
    """Write a command's files into a staging folder inside ``out``, then move them into place.

    Usage::

        with Staged(out, "simulate") as st:
            np.savez(st.path("7.npz"), ...)
            st.commit({"fingerprint": ...})

    ``path(name)`` returns where to write ``name`` (relative to ``out``; encoded names only).
    ``commit`` renames every staged file into ``out``, removes the files of the previous run of
    the same command that were not written again, and records the new list in
    ``.cobev-<command>.json``. Leaving the block without ``commit`` (an error, Ctrl-C) removes
    the staging folder and leaves ``out`` as it was.
    """

    def __init__(self, out: Path, command: str) -> None:
        self.out = Path(out)
        self.command = command
        self.dir: Path | None = None

    def __enter__(self) -> Staged:
        self.dir = Path(tempfile.mkdtemp(dir=self.out, prefix=".cobev-stage-"))
        return self

    def path(self, name: str) -> Path:
        from cobev.data.names import inside

        assert self.dir is not None, "use Staged as a context manager"
        p = inside(self.dir, name)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def commit(self, record: dict | None = None, also_old: list[str] = ()) -> list[str]:
        """Move the staged files into ``out``; returns their names (relative, sorted).

        ``also_old`` names earlier outputs to clear that no manifest recorded (outputs of a
        version before manifests).
        """
        from cobev.data.names import inside

        assert self.dir is not None
        new = sorted(str(p.relative_to(self.dir)) for p in self.dir.rglob("*") if p.is_file())
        old = (read_manifest(self.out, self.command) or {}).get("files", [])
        old = (list(old) if isinstance(old, list) else []) + list(also_old)
        for name in new:
            target = inside(self.out, name)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.dir / name, target)
        for name in set(map(str, old)) - set(new):
            try:
                target = inside(self.out, str(name))
            except ValueError:
                continue
            if target.is_file() and not target.is_symlink():
                target.unlink()
        write_json_atomic(manifest_path(self.out, self.command),
                          {"command": self.command, "files": new, **(record or {})})
        return new

    def __exit__(self, *exc) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
