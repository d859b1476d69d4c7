"""How a recording looks in the viewer: class ids and colours, nominal box heights, the default blueprint."""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from server.recording import paths
from server.recording.paths import Signal
from unity_protocol.messages import AgentLabel

# Class ids of the scene's annotation context: agents by wire label, then the ego and markers.
AGENT_CLASS_IDS: dict[AgentLabel, int] = {label: i + 1 for i, label in enumerate(AgentLabel)}
EGO_CLASS_ID = 10
PLAN_CLASS_ID = 11
PATH_CLASS_ID = 12
COLLISION_CLASS_ID = 13
REPLAN_CLASS_ID = 14
INFRACTION_CLASS_ID = 15
# Nominal box heights (the wire carries none): metres.
AGENT_HEIGHT_M: dict[AgentLabel, float] = {
    AgentLabel.CAR: 1.6,
    AgentLabel.TRUCK: 3.2,
    AgentLabel.CYCLIST: 1.7,
    AgentLabel.PEDESTRIAN: 1.8,
    AgentLabel.UNKNOWN: 1.5,
}
EGO_HEIGHT_M = 1.6


def annotation_context() -> rr.AnnotationContext:
    """Labels (and marker colours) for the class ids above; logged once, static, on ``scene``."""
    classes = [rr.AnnotationInfo(id=i, label=label.value) for label, i in AGENT_CLASS_IDS.items()]
    classes += [
        rr.AnnotationInfo(id=EGO_CLASS_ID, label="ego", color=(0, 210, 90)),
        rr.AnnotationInfo(id=PLAN_CLASS_ID, label="plan", color=(255, 0, 255)),
        rr.AnnotationInfo(id=PATH_CLASS_ID, label="driven path", color=(255, 255, 255)),
        rr.AnnotationInfo(id=COLLISION_CLASS_ID, label="collision", color=(255, 30, 30)),
        rr.AnnotationInfo(id=REPLAN_CLASS_ID, label="re-planned", color=(255, 170, 0)),
        rr.AnnotationInfo(id=INFRACTION_CLASS_ID, label="infraction", color=(255, 220, 0)),
    ]
    return rr.AnnotationContext(classes)


SERIES_VIEWS: dict[Signal, str] = {
    Signal.SPEED: "Speed (m/s)",
    Signal.CONTROLS: "Commanded forces (N)",
    Signal.FORCES: "Forces (N)",
    Signal.STEERING: "Steering (rad)",
    Signal.LATENCY: "Planner latency (ms)",
    Signal.SAFETY_TTC: "Safety: time to collision (s)",
    Signal.REPLAN_ADE: "Re-planned: ADE from the logged plan (m)",
}


def default_blueprint() -> rrb.Blueprint:
    """3D world on the left; raster, tabbed time series and the event log on the right."""
    series = rrb.Tabs(
        *(rrb.TimeSeriesView(name=name, origin=paths.signal_origin(s)) for s, name in SERIES_VIEWS.items())
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="World", origin=f"/{paths.SCENE}"),
            rrb.Vertical(
                rrb.Spatial2DView(name="BEV raster", origin=f"/{paths.RASTER}"),
                series,
                rrb.TextLogView(name="Events", origin=f"/{paths.EVENTS}"),
                row_shares=[2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
    )
