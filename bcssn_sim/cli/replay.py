"""``bcssn-sim replay FILE.rrd``: open a recording in the Rerun viewer, or summarise it without one.

bcssn-sim replay runs/20260101-120000-demo.rrd             # native viewer
bcssn-sim replay runs/...rrd --web                         # web viewer on 127.0.0.1: open the URL it prints
bcssn-sim replay runs/...rrd --summary [--json out.json]   # episodes, steps, collisions, infractions, safety
bcssn-sim replay --compare A.rrd B.rrd [--web]             # two runs of an episode side by side, step by step
"""

import argparse
import sys
from pathlib import Path

HELP = "open a recorded .rrd in the Rerun viewer, or summarise it"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the replay arguments to ``parser`` and set ``run``."""
    parser.add_argument(
        "file", metavar="FILE.rrd", type=Path, nargs="?", help="a recording written by serve / demo / eval / replan"
    )
    parser.add_argument(
        "--compare",
        nargs=2,
        type=Path,
        metavar=("A.rrd", "B.rrd"),
        help="show two recordings side by side in one viewer, aligned on their step timelines (e.g. one episode "
        "driven by two planners)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, metavar="PATH", help="with --compare: keep the combined recording here"
    )
    parser.add_argument(
        "--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print the URL that opens the file"
    )
    parser.add_argument("--web-port", type=int, default=9090, help="port of the web viewer (default 9090)")
    parser.add_argument(
        "--summary",
        action="store_true",
        help="print what the file holds (episodes, steps, collisions, infractions by kind, safety); no viewer",
    )
    parser.add_argument("--json", metavar="PATH", type=Path, help="write the summary as JSON (implies --summary)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.compare is not None:
        return _compare(args)
    if args.file is None:
        print("replay: give FILE.rrd, or --compare A.rrd B.rrd", file=sys.stderr)
        return 2
    if not args.file.is_file():
        print(f"replay: no such file: {args.file}", file=sys.stderr)
        return 2
    # Imported here so that `bcssn-sim --help` does not load the Rerun SDK.
    from server.recording import RecordingReadError, ViewerError, format_summary, open_viewer, summarize_recording

    if not (args.summary or args.json):
        try:
            return open_viewer(args.file, web=args.web, web_port=args.web_port)
        except ViewerError as exc:
            print(f"replay: {exc}", file=sys.stderr)
            return 1
    try:
        summary = summarize_recording(args.file)
    except RecordingReadError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(summary.model_dump_json(indent=2) + "\n")
        print(f"summary written to {args.json}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    import tempfile

    from server.recording import ViewerError, compare_recordings, open_viewer

    missing = [str(p) for p in args.compare if not p.is_file()]
    if missing:
        print(f"replay: no such file: {', '.join(missing)}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bcssn-compare-") as tmp:
        first, second = args.compare
        combined = compare_recordings(first, second, args.out or Path(tmp) / "compare.rrd")
        if args.out is not None:
            print(f"combined recording written to {combined}", flush=True)
        try:
            return open_viewer(combined, web=args.web, web_port=args.web_port)
        except ViewerError as exc:
            print(f"replay: {exc}", file=sys.stderr)
            return 1
