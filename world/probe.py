"""The probe road: one straight lane along +x (3.5 m wide, from x = -50 m to 100 km), in wire form, and the
lockstep observations of an ego driving it at a constant speed with no traffic. What server tests, the
fuzzer, the soak test and the closed-loop bench step with, where the mock world's town would only add cost
and variance."""

from unity_protocol.messages import EgoState, Lane, MapMessage, Observation

PROBE_LANE_ID = "a"
PROBE_START_X_M = -50.0
PROBE_END_X_M = 1e5
PROBE_HALF_WIDTH_M = 1.75
PROBE_STEP_S = 0.1


def probe_map(world_id: str, episode_id: int = 0) -> MapMessage:
    """The probe road as world ``world_id`` sends it for episode ``episode_id``."""
    xs = (PROBE_START_X_M, PROBE_END_X_M)
    return MapMessage(
        world_id=world_id,
        episode_id=episode_id,
        route=[PROBE_LANE_ID],
        lanes=[
            Lane(
                lane_id=PROBE_LANE_ID,
                centerline=[(x, 0.0) for x in xs],
                left_boundary=[(x, PROBE_HALF_WIDTH_M) for x in xs],
                right_boundary=[(x, -PROBE_HALF_WIDTH_M) for x in xs],
            )
        ],
    )


def probe_observation(world_id: str, step: int, speed_mps: float = 10.0, episode_id: int = 0) -> Observation:
    """Step ``step`` of an ego that left x = 0 at ``speed_mps`` along the lane's centre (world frame)."""
    t_s = PROBE_STEP_S * step
    return Observation(
        world_id=world_id,
        episode_id=episode_id,
        step=step,
        sim_time_s=t_s,
        ego=EgoState(x_m=speed_mps * t_s, y_m=0.0, yaw_rad=0.0, vx_mps=speed_mps, vy_mps=0.0),
    )
