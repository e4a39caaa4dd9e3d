"""``cobev serve``: the viser dashboard (app/) on a data root."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.common import add_data_option


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="open the dashboard in a browser (scenarios, sensing, forecasts, fusion, edits)",
        description=(
            "Serve the interactive dashboard: browse scenarios ranked by criticality, see lidar "
            "rays, shadow masks, forecasts, SDF costmaps and the 64 candidates, toggle "
            "communicators, switch fusion modes, drag occluders, and export what you built. "
            "Each browser gets its own session. Binds 127.0.0.1 unless --host says otherwise; "
            "the printed URL carries a per-run access token (?token=...), and the websocket "
            "refuses pages from any other origin. A bad data root stops it at start-up with one "
            "error line; a bad recording found later is skipped with a browser notification."
        ),
    )
    add_data_option(p, multiple=True)
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only); other machines "
        "still need the token in the printed URL",
    )
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument(
        "--results",
        type=Path,
        action="append",
        default=[],
        metavar="DIR",
        help="output folder of 'cobev identify' or 'cobev evaluate' (scenario index, "
        "Figure 4, Table 1); repeatable",
    )
    p.add_argument("--weights", type=Path, default=None, metavar="FILE",
                   help="forecaster weights for every session, e.g. made by `cobev train --data` "
                        "(default: the shipped assets/forecaster.pt)")
    p.add_argument("--table-scenarios", type=int, default=None, metavar="N",
                   help="without --results (or <root>/evaluate/table.md), compute Table 1 in "
                        "the background on the first N critical scenarios of the index and show "
                        "it in the Paper tab (default 20; 0: do not compute)")
    p.add_argument("--method", action="append", default=[], metavar="MODULE:ATTR[:NAME[:N_COM]]",
                   help="add a fusion mode from your own code (as `cobev evaluate --method`; "
                        "docs/methods.md); repeatable")
    p.add_argument("--no-plugins", action="store_true",
                   help="do not load the methods of installed 'cobev.methods' entry points")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from cobev.pipeline.plugins import MethodSpec, load_for_cli

    # Methods from outside become modes before the dashboard's modules read the mode list.
    load_for_cli([MethodSpec.parse(t) for t in args.method], not args.no_plugins, "serve")
    from cobev.cli.common import resolve_data
    from cobev_app.server import serve

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    from cobev_app.model.paper import TABLE_SCENARIOS

    n = TABLE_SCENARIOS if args.table_scenarios is None else args.table_scenarios
    if n < 0:
        raise ValueError(f"--table-scenarios must be 0 or more, got {n}")
    if args.weights is not None:  # validated first: a bad file is one line, nothing started
        from cobev.forecast import load_forecaster

        load_forecaster(args.weights, for_pipeline=True)
    roots = [resolve_data(p) for p in args.data] if args.data else None
    serve(roots, host=args.host, port=args.port, results=args.results, weights=args.weights,
          table_scenarios=n)
    return 0
