"""``bcssn-sim wirelog LOG``: what a wire log (``serve --record-wire``) holds, episode by episode, and its
episodes as l5kit dataset directories (``--l5kit DIR``) for l5kit's own tools and ``train``."""

import argparse
import json
import sys
from pathlib import Path

HELP = "list a wire log's episodes (steps, torn bytes, versions); --l5kit DIR exports them as l5kit datasets"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, metavar="LOG", help="a wire log file (.bcwl) or a directory of them")
    parser.add_argument(
        "--l5kit",
        type=Path,
        default=None,
        metavar="DIR",
        help="write each episode with a map as an l5kit dataset directory DIR/<world>-<episode> (zarr, "
        "semantic_map/semantic_map.pb, meta.json)",
    )
    parser.add_argument("--json", action="store_true", help="print the listing as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bcssn_sim.run.from_log import export_l5kit
    from server.wirelog import WireLogError, log_files, read_episodes

    try:
        if not args.log.exists() or not log_files(args.log):
            raise WireLogError(f"no wire log at {args.log}")
        episodes = read_episodes(args.log)
    except WireLogError as exc:  # not a log, or one cut inside its header: one line, exit 2
        print(f"bcssn-sim wirelog: {exc}", file=sys.stderr)
        return 2
    rows = []
    for episode in episodes:
        row = {
            "path": str(episode.path),
            "world_id": episode.world_id,
            "episode_id": episode.episode_id,
            "scenario": episode.scenario,
            "seed": episode.seed,
            "steps": len(episode.steps),
            "ended": episode.end is not None,
            "torn_bytes": episode.torn_bytes,
            "planner": episode.header.get("planner"),
        }
        if args.l5kit is not None and episode.map_message is not None and episode.steps:
            target = args.l5kit / f"{episode.world_id}-{episode.episode_id}"
            row["l5kit"] = str(export_l5kit(episode, target))
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for row in rows:
        where = "" if "l5kit" not in row else f" -> {row['l5kit']}"
        torn = "" if not row["torn_bytes"] else f", {row['torn_bytes']} torn bytes at the end"
        print(
            f"{row['world_id']} episode {row['episode_id']}: {row['steps']} steps"
            f"{'' if row['ended'] else ' (no end)'}{torn}, scenario {row['scenario']} seed {row['seed']}{where}"
        )
    return 0
