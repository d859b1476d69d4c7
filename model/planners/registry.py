"""Planner registry: name -> factory. The server, demo and eval build planners only through here."""

import argparse
from collections.abc import Callable
from pathlib import Path

from model.planners.base import Planner


def _expert(checkpoint: Path | None) -> Planner:
    from model.planners.expert import ExpertPlanner

    return ExpertPlanner()


def _constant_velocity(checkpoint: Path | None) -> Planner:
    from model.planners.constant_velocity import ConstantVelocityPlanner

    return ConstantVelocityPlanner()


def _bcssn(checkpoint: Path | None) -> Planner:
    from model.planners.learned import NetworkPlanner, default_checkpoint_path

    return NetworkPlanner(checkpoint or default_checkpoint_path())


def _network(checkpoint: Path | None) -> Planner:
    from model.planners.learned import NetworkPlanner

    if checkpoint is None:
        raise ValueError("planner 'network' needs --checkpoint (any trained network: bcssn, resnet50, repvgg, vit)")
    return NetworkPlanner(checkpoint)


PLANNERS: dict[str, Callable[[Path | None], Planner]] = {
    "expert": _expert,
    "constant-velocity": _constant_velocity,
    "bcssn": _bcssn,
    "network": _network,
}
"""``bcssn`` is the shipped checkpoint unless one is given; ``network`` loads any checkpoint (its config names the network)."""


def make_planner(name: str, checkpoint: Path | None = None) -> Planner:
    """Build a planner by registry name; unknown names list the known ones."""
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None
    return factory(checkpoint)


def add_planner_arguments(parser: argparse.ArgumentParser) -> None:
    """``--planner`` and ``--checkpoint``, as every sub-command that builds a planner takes them."""
    parser.add_argument("--planner", default="bcssn", choices=sorted(PLANNERS),
                        help="planner to drive with (default: bcssn with the shipped checkpoint)")
    parser.add_argument("--checkpoint", type=Path, help="checkpoint of a learned planner (default: the shipped BCSSN)")
