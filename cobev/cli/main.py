"""The ``cobev`` command: one argparse parser, one module per subcommand.

Each subcommand module ``cobev.cli.<name>`` exposes ``add_parser(subparsers)`` and
``run(args) -> int``; heavy imports (torch, viser) happen inside ``run`` so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

#: Subcommands in the order ``--help`` lists them.
SUBCOMMANDS = ("synth", "simulate", "identify", "augment", "train", "evaluate", "serve")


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
        return int(args.run(args) or 0)
    except (DataError, ValueError, KeyError, FileNotFoundError, FileExistsError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"cobev {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cobev {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
