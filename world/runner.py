"""The mock world as a process: episodes over the scenario suite through ``bridge.WorldClient`` in
lockstep, exactly as Unity talks to the server."""

import logging

from tqdm import tqdm

from bridge.client import ServerUnavailable, WorldClient
from unity_protocol.messages import EpisodeEnd
from world.fallback import BrakeOnPlannerError
from world.loop import run_episode
from world.metrics import EpisodeMetrics
from world.recording import EpisodeRecorder
from world.sim import MockWorld

log = logging.getLogger(__name__)


class RunInterrupted(ServerUnavailable):
    """No server came back within the client's deadline; ``episodes`` are the ones that finished before."""

    def __init__(self, cause: ServerUnavailable, episodes: list[EpisodeMetrics]) -> None:
        super().__init__(str(cause))
        self.episodes = episodes


def run_episodes(client: WorldClient, world: MockWorld, schedule: list[tuple[str, int]],
                 recorder: EpisodeRecorder | None = None, progress: bool = True) -> list[EpisodeMetrics]:
    """For each (scenario, seed): send the map, step until done, report the episode's end.

    ``client`` must be connected. Episode ids count from 0 in schedule order. Raises RunInterrupted,
    carrying the finished episodes, when the server stays away past the client's deadline.
    """
    results: list[EpisodeMetrics] = []
    try:
        _run(client, world, schedule, recorder, progress, results)
    except ServerUnavailable as exc:
        raise RunInterrupted(exc, results) from exc
    return results


def _run(client: WorldClient, world: MockWorld, schedule: list[tuple[str, int]], recorder: EpisodeRecorder | None,
         progress: bool, results: list[EpisodeMetrics]) -> None:
    act = BrakeOnPlannerError(client.step, client.hello.vehicle)
    bar = tqdm(total=len(schedule), unit="episode", disable=not progress)
    for episode_id, (scenario, seed) in enumerate(schedule):
        world.reset(scenario, seed, episode_id)
        client.send_map(world.map_message(client.world_id))
        metrics = run_episode(world, client.world_id, act, recorder)
        client.end_episode(EpisodeEnd(world_id=client.world_id, episode_id=episode_id, scenario=scenario, seed=seed,
                                      steps=metrics.steps, miles=metrics.miles, collisions=metrics.collisions))
        results.append(metrics)
        bar.set_postfix(scenario=scenario, collisions=sum(metrics.collisions.values()))
        bar.update()
    bar.close()
    if act.braked:
        log.warning("world %s braked on %s planner errors", client.world_id, dict(act.braked))
