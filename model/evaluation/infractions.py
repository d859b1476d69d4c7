"""An episode's infractions as events: what, when (first and last step), where and how much, from its trace.

The per-episode terms of ``model.evaluation.driving`` say how many seconds an episode spent off the road or
over the limit; these events say which steps, where the ego was and by how much, so that a recording can put
each one on its timeline (``server.recording``) and a reader can count them per episode. They are computed from
the same trace with the same per-step rules (``TraceContext``'s masks and the metrics' public per-step
functions), so an episode's events of a kind last, together, what its term says (``infraction_seconds``;
``tests/test_infractions.py`` checks it kind by kind):

    kind                the steps                                    amount (unit)                  the term
    off_road            an ego corner > 0.3 m outside every lane     farthest corner outside (m)    off_road_s
    off_lane            across lanes, less the lane changes          the stretch's seconds (s)      off_lane_s
    wrong_way           moving, the centre only in lanes running     metres moved against the       wrong_way_s
                        against the ego's heading                    lane's direction (m)
    speeding            over the ego's lane's limit                  the most over the limit (m/s)  speeding_s
    comfort             a comfort quantity past nuPlan's bound       the worst quantity (its unit)  duration_s * (1 -
                                                                                                    comfort_within_fraction)
    low_ttc             time to collision below 0.95 s               least time to collision (s)    ttc_below_bound_s
    at_fault_collision  the collision's step (an event each)         the ego's speed (m/s)          at_fault_collisions

An event is a maximal run of consecutive steps of its kind (a collision: its step); ``where`` is the ego's centre
at the step where the amount peaks. The rules are ``driving``'s: see its module docstring.
"""

from collections.abc import Iterator

import numpy as np
from pydantic import BaseModel, Field

from model.evaluation.driving import (
    COMFORT_LIMITS,
    LANE_CHANGE_MAX_S,
    LEAST_MIN_TTC_S,
    SPEEDING_TOLERANCE_MPS,
    STOPPED_SPEED_MPS,
    AtFault,
    Comfort,
    DrivingTerms,
    EpisodeTrace,
    TimeToCollision,
    TraceContext,
)
from model.polyline import project

OFF_ROAD = "off_road"
OFF_LANE = "off_lane"
WRONG_WAY = "wrong_way"
SPEEDING = "speeding"
COMFORT = "comfort"
LOW_TTC = "low_ttc"
AT_FAULT_COLLISION = "at_fault_collision"
INFRACTION_KINDS = (OFF_ROAD, OFF_LANE, WRONG_WAY, SPEEDING, COMFORT, LOW_TTC, AT_FAULT_COLLISION)

_COMFORT_UNITS = {
    "min_lon_accel_mps2": ("longitudinal acceleration", "m/s^2"),
    "max_lon_accel_mps2": ("longitudinal acceleration", "m/s^2"),
    "max_abs_lat_accel_mps2": ("lateral acceleration", "m/s^2"),
    "max_abs_yaw_rate_radps": ("yaw rate", "rad/s"),
    "max_abs_yaw_accel_radps2": ("yaw acceleration", "rad/s^2"),
    "max_abs_lon_jerk_mps3": ("longitudinal jerk", "m/s^3"),
    "max_abs_mag_jerk_mps3": ("jerk", "m/s^3"),
}


class Infraction(BaseModel):
    """One infraction of an episode: trace steps ``first_step``..``last_step`` (indices into the trace)."""

    kind: str = Field(description=f"one of {', '.join(INFRACTION_KINDS)}")
    first_step: int
    last_step: int
    peak_step: int = Field(description="the step where the amount peaks")
    x_m: float = Field(description="the ego's centre at the peak step, world frame")
    y_m: float
    amount: float = Field(description="how much (see the module docstring, kind by kind)")
    unit: str
    seconds: float = Field(description="the steps' duration (0 for a collision, which is an instant)")
    detail: str = ""

    def describe(self) -> str:
        """One line: what, when, how much, where."""
        steps = (
            f"step {self.first_step}"
            if self.first_step == self.last_step
            else f"steps {self.first_step}-{self.last_step}"
        )
        lasting = f", {self.seconds:.1f} s" if self.seconds and self.kind != OFF_LANE else ""  # off-lane: its amount
        detail = f" ({self.detail})" if self.detail else ""
        return (
            f"{self.kind} {steps}: {self.amount:.2f} {self.unit}{detail}{lasting}, "
            f"at ({self.x_m:.1f}, {self.y_m:.1f}) m"
        )


def infractions(trace: EpisodeTrace) -> list[Infraction]:
    """Every infraction of ``trace``, ordered by first step (then kind)."""
    context = TraceContext(trace)
    found = [
        *_off_road(context),
        *_off_lane(context),
        *_wrong_way(context),
        *_speeding(context),
        *_comfort(context),
        *_low_ttc(context),
        *_at_fault(context),
    ]
    return sorted(found, key=lambda e: (e.first_step, INFRACTION_KINDS.index(e.kind)))


def infraction_counts(events: list[Infraction]) -> dict[str, int]:
    """Kind -> number of events, every kind (0 where none)."""
    return {kind: sum(e.kind == kind for e in events) for kind in INFRACTION_KINDS}


def infraction_seconds(events: list[Infraction]) -> dict[str, float]:
    """Kind -> the events' seconds together, every kind."""
    return {kind: float(sum(e.seconds for e in events if e.kind == kind)) for kind in INFRACTION_KINDS}


def term_seconds(terms: DrivingTerms) -> dict[str, float | None]:
    """The seconds the per-episode terms give each timed kind (what ``infraction_seconds`` must equal), and the
    at-fault collisions' count."""
    comfort = None
    if terms.comfort_within_fraction is not None:
        comfort = (1.0 - terms.comfort_within_fraction) * terms.duration_s
    return {
        OFF_ROAD: terms.off_road_s,
        OFF_LANE: terms.off_lane_s,
        WRONG_WAY: terms.wrong_way_s,
        SPEEDING: terms.speeding_s,
        COMFORT: comfort,
        LOW_TTC: terms.ttc_below_bound_s,
        AT_FAULT_COLLISION: terms.at_fault_collisions,
    }


# ------------------------------------------------------------------------------------------------ the kinds


def _runs(mask: np.ndarray) -> Iterator[tuple[int, int]]:
    """(first, last) of each maximal run of True in ``mask``."""
    flags = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(flags.astype(np.int8)))
    for first, end in zip(edges[0::2], edges[1::2], strict=True):
        yield int(first), int(end) - 1


def _events(
    context: TraceContext,
    kind: str,
    mask: np.ndarray,
    amount: np.ndarray,
    unit: str,
    peak: str = "max",
    detail: object = None,
) -> Iterator[Infraction]:
    """One event per run of ``mask``; its amount the run's max (or min, or sum) of ``amount``; ``detail`` a
    function of the peak step, or None."""
    t = context.trace
    for first, last in _runs(mask):
        values = amount[first : last + 1]
        offset = int(np.argmin(values)) if peak == "min" else int(np.argmax(values))
        at = first + offset
        value = float(values.sum()) if peak == "sum" else float(values[offset])
        yield Infraction(
            kind=kind,
            first_step=first,
            last_step=last,
            peak_step=at,
            x_m=float(t.ego_xy_m[at, 0]),
            y_m=float(t.ego_xy_m[at, 1]),
            amount=value,
            unit=unit,
            seconds=(last - first + 1) * t.dt_s,
            detail=detail(at) if callable(detail) else "",
        )


def _outside_every_lane_m(context: TraceContext, points: np.ndarray) -> np.ndarray:
    """(P,) how far each point lies outside every lane (0 inside one): the lateral excess beyond a lane's
    half-width, on the lanes whose length the point is beside (as ``LaneGeometry.locate`` tests). The lanes
    within 10 m of a point first, all lanes for a point none of those is beside."""
    best = np.full(len(points), np.inf)
    for margin in (10.0, np.inf):
        todo = ~np.isfinite(best)
        if not todo.any():
            break
        for lane in context.geometry.lanes:
            near = todo & np.all((points >= lane.low - margin) & (points <= lane.high + margin), axis=1)
            if not near.any():
                continue
            s, d = project(lane.path, points[near])
            left = np.interp(s, lane.path.s, lane.half_left_m)
            right = np.interp(s, lane.path.s, lane.half_right_m)
            along = (s >= -1e-6) & (s <= lane.path.length_m + 1e-6)
            excess = np.where(along, np.maximum(np.maximum(d - left, -d - right), 0.0), np.inf)
            best[near] = np.minimum(best[near], excess)
    return best


def _off_road(context: TraceContext) -> Iterator[Infraction]:
    if not context.has_lanes:
        return
    mask = context.off_road
    amount = np.zeros(context.trace.steps)
    steps = np.flatnonzero(mask)
    if len(steps):
        corners = context.corners[steps].reshape(-1, 2)
        amount[steps] = _outside_every_lane_m(context, corners).reshape(-1, 4).max(1)
    yield from _events(context, OFF_ROAD, mask, amount, "m", detail=lambda _: "a corner outside every lane")


def _off_lane(context: TraceContext) -> Iterator[Infraction]:
    """Steps across lanes, less the lane changes: a stretch that ends in another lane (not one the ego's lane
    continues into) within LANE_CHANGE_MAX_S is one; of a longer one, the steps past that are counted."""
    if not context.has_lanes:
        return
    across, lane = context.across_lanes, context.ego_lane
    connected, steps = context.geometry.connected, context.trace.steps
    limit = int(round(LANE_CHANGE_MAX_S / context.trace.dt_s))
    mask = np.zeros(steps, dtype=bool)
    for first, last in _runs(across):
        end = last + 1
        before = int(lane[first - 1]) if first > 0 else -1
        after = int(lane[end]) if end < steps else -1
        changed = before >= 0 and after >= 0 and after not in connected[before]
        mask[first + limit if changed else first : end] = True
    seconds = np.full(steps, context.trace.dt_s)
    yield from _events(context, OFF_LANE, mask, seconds, "s", peak="sum", detail=lambda _: "not a lane change")


def _wrong_way(context: TraceContext) -> Iterator[Infraction]:
    if not context.has_lanes:
        return
    t = context.trace
    inside, heading = context.centre_lanes
    motion = np.diff(t.ego_xy_m, axis=0, append=t.ego_xy_m[-1:])
    direction = np.nan_to_num(heading)
    along = np.cos(direction) * motion[:, :1] + np.sin(direction) * motion[:, 1:]
    along = np.where(inside.any(1), np.where(inside, along, -np.inf).max(1), 0.0)
    against = np.maximum(-along, 0.0)
    mask = inside.any(1) & ~context.aligned.any(1) & (context.speed_mps > STOPPED_SPEED_MPS)
    yield from _events(
        context, WRONG_WAY, mask, against, "m", peak="sum", detail=lambda _: "moved against the lane's direction"
    )


def _speeding(context: TraceContext) -> Iterator[Infraction]:
    lanes = context.geometry.lanes
    if not lanes or all(lane.speed_limit_mps is None for lane in lanes):
        return
    limits = np.array([lane.speed_limit_mps or np.inf for lane in lanes])
    limit = np.where(context.aligned, limits, np.inf).min(1)  # the ego's lane's; none off every lane
    excess = np.where(np.isfinite(limit), np.maximum(context.speed_mps - limit, 0.0), 0.0)
    mask = excess > SPEEDING_TOLERANCE_MPS
    yield from _events(
        context,
        SPEEDING,
        mask,
        excess,
        "m/s",
        detail=lambda at: f"{context.speed_mps[at]:.2f} m/s in a {limit[at]:.2f} m/s lane",
    )


def _comfort(context: TraceContext) -> Iterator[Infraction]:
    t = context.trace
    if t.steps < 3:
        return
    values = Comfort.series(t)
    # each quantity's exceedance as a share of its bound: the worst one names the step's event
    shares = {}
    for key, bound in COMFORT_LIMITS.items():
        over = bound - values[key] if key == "min_lon_accel_mps2" else values[key] - bound
        shares[key] = over / abs(bound)
    names = list(shares)
    share = np.stack([shares[k] for k in names])  # (Q, T)
    worst = np.argmax(share, axis=0)
    mask = share.max(0) > 0.0

    def detail(at: int) -> str:
        key = names[int(worst[at])]
        what, _ = _COMFORT_UNITS[key]
        bound = COMFORT_LIMITS[key]
        return f"{what} past nuPlan's bound {bound:g}"

    for event in _events(context, COMFORT, mask, share.max(0), "", detail=detail):
        key = names[int(worst[event.peak_step])]
        event.amount = float(values[key][event.peak_step])
        event.unit = _COMFORT_UNITS[key][1]
        yield event


def _low_ttc(context: TraceContext) -> Iterator[Infraction]:
    ttc = TimeToCollision.per_step(context)
    mask = ttc < LEAST_MIN_TTC_S
    yield from _events(context, LOW_TTC, mask, ttc, "s", peak="min", detail=lambda _: f"below {LEAST_MIN_TTC_S} s")


def _at_fault(context: TraceContext) -> Iterator[Infraction]:
    t = context.trace
    for fault in AtFault.classify(context):
        if not fault.at_fault:
            continue
        yield Infraction(
            kind=AT_FAULT_COLLISION,
            first_step=fault.step,
            last_step=fault.step,
            peak_step=fault.step,
            x_m=float(t.ego_xy_m[fault.step, 0]),
            y_m=float(t.ego_xy_m[fault.step, 1]),
            amount=float(context.speed_mps[fault.step]),
            unit="m/s",
            seconds=0.0,
            detail=f"{fault.type.value} collision with {fault.agent_class} track {fault.track_id}, {fault.kind}",
        )
