"""The mock world's answer to a step the server's planner failed (planner_failed / planner_timeout): brake to
a stop for that step, as the Unity package does (bridge.unity_client.brake_to_stop is its Python twin), and
count it. Any other refusal is a bug of the world or the server and still ends the run."""

import logging
from collections import Counter

from bridge.unity_client import brake_to_stop
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import Action, Observation, VehicleParams
from world.loop import Act

PLANNER_ERRORS = (ErrorCode.PLANNER_FAILED, ErrorCode.PLANNER_TIMEOUT)
log = logging.getLogger(__name__)


class BrakeOnPlannerError:
    """Wraps a world's ``act`` (e.g. ``WorldClient.step``); ``braked`` counts the steps by error code."""

    def __init__(self, act: Act, vehicle: VehicleParams) -> None:
        self.act = act
        self.vehicle = vehicle
        self.braked: Counter[str] = Counter()

    def __call__(self, observation: Observation) -> Action:
        try:
            return self.act(observation)
        except ProtocolError as exc:
            return self.answer(observation, exc)

    def answer(self, observation: Observation, answer: Action | ProtocolError) -> Action:
        """The action for ``observation`` given the server's answer (a pool's, per world): itself, or a brake for a
        planner error; any other refusal is raised."""
        if isinstance(answer, Action):
            return answer
        exc = answer
        if exc.code not in PLANNER_ERRORS:
            raise exc
        if not self.braked:
            log.warning(
                "world %s: the server's planner failed a step (%s); braking for such steps", observation.world_id, exc
            )
        self.braked[exc.code.value] += 1
        return brake_to_stop(observation, self.vehicle)
