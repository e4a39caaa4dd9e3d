"""The ``cobev`` command: one argparse parser, one module per subcommand.

Each subcommand module ``cobev.cli.<name>`` exposes ``add_parser(subparsers)`` and
``run(args) -> int``; heavy imports (torch, viser) happen inside ``run`` so ``--help`` stays fast.

Every command with ``--out`` is refused (exit 2) when ``--out`` is, contains or lies in the data
folders of an input (:func:`cobev.cli.common.check_out_vs_inputs`), and runs holding the lock of
``--out`` (:class:`cobev.cli.common.OutLock`): a second run into a folder another run is writing
exits 2 at once. Bad input (``DataError``, ``ValueError``, ``KeyError``) and system errors
(``OSError``: a full disk, a permission) print one ``cobev <command>: error: ...`` line and exit
2; Ctrl-C prints ``interrupted`` and exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

#: Subcommands in the order ``--help`` lists them.
SUBCOMMANDS = ("synth", "simulate", "identify", "augment", "train", "evaluate", "export", "serve")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cobev",
        description=(
            "Identify and overcome communication-critical self-driving scenarios "
            "(Glaser & Kira, 'We Need to Talk'). Every command accepts --data ROOT, an "
            "INTERACTION-format data root; without it the built-in synthetic root is used "
            "(generated on first use)."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"cobev.cli.{name}")
        except ModuleNotFoundError as exc:  # a subcommand not built yet in this checkout
            if exc.name != f"cobev.cli.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from cobev.data.errors import DataError

    warnings.simplefilter("default")
    try:
        if getattr(args, "out", None) is not None:
            from cobev.cli.common import OutLock, check_out_vs_inputs, input_paths

            check_out_vs_inputs(args.out, input_paths(args))
            with OutLock(args.out, args.command) as lock:  # one writer per --out
                rc = int(args.run(args) or 0)
                lock.succeeded = rc == 0
                return rc
        return int(args.run(args) or 0)
    except (DataError, ValueError, KeyError, OSError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        if isinstance(exc, OSError) and not isinstance(exc, (FileNotFoundError, FileExistsError)):
            message = (f"{exc.strerror or exc} ({exc.filename})" if exc.filename
                       else exc.strerror or exc)
        print(f"cobev {args.command}: error: {message}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"cobev {args.command}: error: out of memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        note = f"; {exc.args[0]}" if exc.args else ""
        print(f"cobev {args.command}: interrupted{note}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
