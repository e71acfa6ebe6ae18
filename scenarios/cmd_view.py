"""`jetracer-ilc view RUN_DIR [--web]`: a run's recording in the rerun viewer."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="open a run's recording in the rerun viewer",
        description="Open RUN_DIR/recording.rrd in the native rerun viewer, or with --web "
        "serve the web viewer on 127.0.0.1 (for a headless machine) and print its URL.",
    )
    p.add_argument("run", type=Path, help="run directory (or a .rrd file)")
    p.add_argument(
        "--web", action="store_true", help="serve the web viewer locally and print its URL"
    )
    p.add_argument("--port", type=int, help="HTTP port of the web viewer (default 9090)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.recording.viewer import view

    return view(args.run, web=args.web, port=args.port)
