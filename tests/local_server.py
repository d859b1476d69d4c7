"""A bcssn-sim server in this process, and ``bcssn-sim world`` run against one."""

from bcssn_sim.cli import main
from bridge.endpoints import free_endpoint
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings


def serve(endpoint: str, planner: str) -> Server:
    """A server of the registry's ``planner`` listening on ``endpoint``; it serves while entered."""
    return Server(ServerSettings(listen=[endpoint], planner=planner), make_planner(planner))


def world_against(planner: str, *flags: str) -> int:
    """The exit code of ``bcssn-sim world --connect ENDPOINT *flags`` against a server of ``planner`` on a free
    endpoint, started for it and stopped after."""
    endpoint = free_endpoint()
    with serve(endpoint, planner):
        return main(["world", "--connect", endpoint, *flags])
