"""What the server remembers about each world, and the rules for when it forgets.

A world is registered by its hello and forgotten when its liveliness token goes or, for a world that
never declared a token, after ``idle_timeout_s`` without a message; a token-less world that has sent no map
``hello_grace_s`` after its hello is forgotten then (a hello costs a sender nothing, so hellos alone must not
hold the server's memory for a whole idle timeout). A second hello for a world id is a
re-announcement when it carries the same ``instance_id``; with another instance id it is refused while
the first one is alive (``world_exists``).
"""

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

from dynamics import ControllerMemory
from model.scene import RoadMap
from server.history import HistoryBuffer
from server.perception import CameraTracker
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import WorldHello

MAX_SERVED = 10_000
"""World ids whose step counts the stats keep (the most recently served)."""
MAPS_KEPT = 2
"""Maps of the latest episodes a world keeps: a late step of the previous episode still finds its map."""
HASHED_MAPS_KEPT = 4
"""Maps a world sent with a ``map_hash`` that the server keeps for its ``same_map_as`` references (latest first)."""
SHARED_MAPS_KEPT = 16
"""Verified maps the server shares between worlds by content digest: worlds on one town plan on one RoadMap
object, so what is cached per map object (prepared map, raster layer) exists once, not once per world."""


@dataclass
class WorldState:
    hello: WorldHello
    road_maps: dict[int, RoadMap] = field(default_factory=dict)  # episode id -> map (the latest MAPS_KEPT)
    hashed_maps: "OrderedDict[str, RoadMap]" = field(default_factory=OrderedDict)  # map_hash -> map, newest last
    camera_tracker: CameraTracker = field(default_factory=CameraTracker)
    history: HistoryBuffer = field(default_factory=HistoryBuffer)  # past scenes of this episode (server.history)
    controller_memory: ControllerMemory = field(default_factory=ControllerMemory)
    steps: int = 0
    errors: int = 0
    registered_s: float = field(default_factory=time.monotonic)
    last_seen_s: float = field(default_factory=time.monotonic)

    @property
    def engaged(self) -> bool:
        """Sent a map since its hello: a world at work, not only an announcement."""
        return bool(self.road_maps or self.hashed_maps)

    def start_episode(self, episode_id: int, road_map: RoadMap) -> None:
        """A new map starts an episode: the controller and the tracker forget the previous one."""
        self.controller_memory = ControllerMemory()
        self.camera_tracker = CameraTracker()
        self.history = HistoryBuffer()
        self.road_maps[episode_id] = road_map
        for old in sorted(self.road_maps)[:-MAPS_KEPT]:
            del self.road_maps[old]

    def keep_map(self, map_hash: str, road_map: RoadMap) -> None:
        """Remember a map under the digest it came with, for this world's later references."""
        self.hashed_maps[map_hash] = road_map
        self.hashed_maps.move_to_end(map_hash)
        while len(self.hashed_maps) > HASHED_MAPS_KEPT:
            self.hashed_maps.popitem(last=False)

    def map_by_hash(self, map_hash: str) -> RoadMap:
        """The map this world sent with ``map_hash``; ProtocolError(NO_MAP) if it is not (or no longer) kept."""
        road_map = self.hashed_maps.get(map_hash)
        if road_map is None:
            raise ProtocolError(
                ErrorCode.NO_MAP,
                f"no map with map_hash {map_hash} from this world (not sent since its hello, or forgotten): "
                "send the whole map",
                field="same_map_as",
            )
        self.hashed_maps.move_to_end(map_hash)
        return road_map


class WorldRegistry:
    """world id -> WorldState, and which worlds hold a liveliness token. Only the server's loop thread touches it."""

    def __init__(self, idle_timeout_s: float, hello_grace_s: float) -> None:
        self.idle_timeout_s = idle_timeout_s
        self.hello_grace_s = min(hello_grace_s, idle_timeout_s)
        self._worlds: dict[str, WorldState] = {}
        self._alive: set[str] = set()  # world ids whose liveliness token is declared now
        self.served: OrderedDict[str, int] = OrderedDict()  # world id -> steps planned, the latest MAX_SERVED ids
        self._shared_maps: OrderedDict[str, RoadMap] = OrderedDict()  # verified map_hash -> map, newest last

    def __len__(self) -> int:
        return len(self._worlds)

    def __contains__(self, world_id: str) -> bool:
        return world_id in self._worlds

    def get(self, world_id: str) -> WorldState | None:
        return self._worlds.get(world_id)

    def touch(self, world_id: str) -> WorldState | None:
        """The world's state, marked as heard from now (None if not registered)."""
        state = self._worlds.get(world_id)
        if state is not None:
            state.last_seen_s = time.monotonic()
        return state

    def register(self, hello: WorldHello) -> WorldState:
        """Register (or re-announce) a world; it starts afresh: its maps are sent again after a hello."""
        current = self._worlds.get(hello.world_id)
        if current is not None and current.hello.instance_id != hello.instance_id and self._is_live(current):
            raise ProtocolError(
                ErrorCode.WORLD_EXISTS,
                f"world {hello.world_id!r} is held by another live session; "
                "pick another world id, or wait until that session is gone",
                field="world_id",
            )
        state = WorldState(hello=hello)
        state.last_seen_s = state.registered_s
        self._worlds[hello.world_id] = state
        return state

    def set_alive(self, world_id: str, alive: bool) -> bool:
        """Record a liveliness change; a token that goes forgets the world. True when state was freed."""
        if alive:
            self._alive.add(world_id)
            return False
        self._alive.discard(world_id)
        return self._worlds.pop(world_id, None) is not None

    def forget_idle(self, now_s: float | None = None) -> list[str]:
        """Forget the token-less worlds not heard from for ``idle_timeout_s``, or without a map ``hello_grace_s``
        after their hello; returns their ids."""
        now_s = time.monotonic() if now_s is None else now_s
        idle = [
            world_id
            for world_id, state in self._worlds.items()
            if world_id not in self._alive and not self._within_time(state, now_s)
        ]
        for world_id in idle:
            del self._worlds[world_id]
        return idle

    def shared_map(self, map_hash: str, make: Callable[[], RoadMap]) -> RoadMap:
        """The one RoadMap for ``map_hash``; ``make`` (which must verify the digest) builds it when none is kept."""
        road_map = self._shared_maps.get(map_hash)
        if road_map is None:
            road_map = make()
            self._shared_maps[map_hash] = road_map
            while len(self._shared_maps) > SHARED_MAPS_KEPT:
                self._shared_maps.popitem(last=False)
        self._shared_maps.move_to_end(map_hash)
        return road_map

    def count_step(self, world_id: str) -> None:
        self.served[world_id] = self.served.get(world_id, 0) + 1
        self.served.move_to_end(world_id)
        if len(self.served) > MAX_SERVED:  # world ids are the senders' choice: the table must not grow with them
            self.served.popitem(last=False)

    def ids(self) -> list[str]:
        return sorted(self._worlds)

    def _is_live(self, state: WorldState) -> bool:
        return state.hello.world_id in self._alive or self._within_time(state, time.monotonic())

    def _within_time(self, state: WorldState, now_s: float) -> bool:
        if not state.engaged:
            return now_s - state.registered_s <= self.hello_grace_s
        return now_s - state.last_seen_s <= self.idle_timeout_s
