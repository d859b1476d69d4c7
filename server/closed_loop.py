"""Closed-loop runs as two processes: a server and a mock world talking over Zenoh on loopback.

``demo`` and ``eval`` share this: start ``bcssn-sim serve`` and ``bcssn-sim world`` as child
processes (the world reaches the server only through Zenoh, exactly as Unity would), wait for the
world to finish the suite, stop the server, merge both sides' figures, print the table.
"""

import argparse
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

SERVER_READY_TIMEOUT_S = 120.0


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on a port the OS says is free now."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return f"tcp/{host}:{sock.getsockname()[1]}"


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "bcssn_sim.cli", *args]


def server_command(args: argparse.Namespace, endpoint: str, stats_path: Path, reference_planner: str | None) -> list[str]:
    command = ["serve", "--listen", endpoint, "--planner", args.planner, "--viewer", args.viewer,
               "--stats-json", str(stats_path), "--log-level", "WARNING"]
    if args.checkpoint:
        command += ["--checkpoint", str(args.checkpoint)]
    if args.safety:
        command.append("--safety")
    if args.no_record:
        command.append("--no-record")
    elif args.record:
        command += ["--record", str(args.record)]
    if reference_planner:
        command += ["--reference-planner", reference_planner]
    return cli_command(*command, *_zenoh_config(args))


def world_command(args: argparse.Namespace, endpoint: str, metrics_path: Path) -> list[str]:
    command = ["world", "--connect", endpoint, "--scenario", args.scenario, "--episodes", str(args.episodes),
               "--seed", str(args.seed), "--json", str(metrics_path), "--perception", args.perception,
               "--ego-model", args.ego_model]
    if args.record_zarr:
        command += ["--record", str(args.record_zarr)]
    return cli_command(*command, *_zenoh_config(args))


def _zenoh_config(args: argparse.Namespace) -> list[str]:
    return [] if args.zenoh_config is None else ["--zenoh-config", str(args.zenoh_config)]


def run_closed_loop(args: argparse.Namespace, reference_planner: str | None) -> int:
    """Run the suite; print the table; write ``args.json``. Returns the world's exit code."""
    from model.planners.registry import PlannerLoadError, find_planner

    try:
        find_planner(args.planner)  # an unknown name fails here, not as a server that never starts
    except PlannerLoadError as exc:
        print(f"bcssn-sim: {exc}", file=sys.stderr)
        return 2
    endpoint = args.listen or free_endpoint()
    with tempfile.TemporaryDirectory(prefix="bcssn-run-") as tmp:
        stats_path, metrics_path = Path(tmp) / "server.json", Path(tmp) / "world.json"
        with serving(server_command(args, endpoint, stats_path, reference_planner)):
            world = subprocess.run(world_command(args, endpoint, metrics_path), env=_child_env())
        if world.returncode != 0 or not metrics_path.exists():
            print(f"the world exited with code {world.returncode}", file=sys.stderr)
            return world.returncode or 1
        metrics = json.loads(metrics_path.read_text())
        if stats_path.exists():
            metrics.update(_eval_fields(json.loads(stats_path.read_text()), reference_planner))
    print(extras_line(metrics))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2) + "\n")
        print(f"metrics written to {args.json}")
    return 0


def _eval_fields(stats: dict, reference_planner: str | None) -> dict:
    fields = {"planner": stats["planner"], "batches": stats["batches"], "mean_batch_size": stats["mean_batch_size"]}
    if reference_planner:
        fields.update({"reference_planner": reference_planner, "ade_m": stats["ade_m"], "fde_m": stats["fde_m"]})
    return fields


def extras_line(metrics: dict) -> str:
    """What the server adds to the world's table (the world prints the table itself)."""
    line = f"server: {metrics['batches']} planner calls, mean batch {metrics['mean_batch_size']:.2f} worlds"
    if "ade_m" in metrics:
        line += f"; ADE {metrics['ade_m']:.2f} m, FDE {metrics['fde_m']:.2f} m against {metrics['reference_planner']}"
    return line


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@contextmanager
def serving(command: list[str]) -> Iterator[str]:
    """Run a ``bcssn-sim serve`` command as a child process until the block ends (then SIGINT: a clean
    close, the recording gets its footer); yields the server's ready line, which it also prints."""
    server = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=_child_env())
    try:
        ready = _wait_ready(server)
        print(ready, flush=True)
        yield ready
    finally:
        _stop(server)


def _wait_ready(server: subprocess.Popen) -> str:
    """The server prints one line once its session is open; silence or anything else is a failed start."""
    readable, _, _ = select.select([server.stdout], [], [], SERVER_READY_TIMEOUT_S)
    line = server.stdout.readline() if readable else ""
    if not line.startswith("bcssn-sim server on"):
        raise RuntimeError(f"the server did not start within {SERVER_READY_TIMEOUT_S:.0f} s "
                           f"(exit code {server.poll()}): {line.strip()}")
    return line.strip()


def _stop(process: subprocess.Popen, timeout_s: float = 30.0) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
