"""The layout a run's recording opens with in the rerun viewer (its default blueprint)."""

from __future__ import annotations

import rerun.blueprint as rrb

from server.live.rerun_entities import BELIEF, BELIEF_BARS, CAMERA, DISPLACEMENT, PERTURBATION, SAMPLE_TIMELINE


def run_blueprint(camera: bool = False) -> rrb.Blueprint:
    """The layout of a run: force plot, displacement/perturbation plot, belief series and bars,
    and with ``camera`` the robot camera's segmentation overlay; the time panel on the ``sample``
    timeline, following the newest sample.

    A run starts without the camera view; the writer sends the layout again with ``camera`` when
    the run's first camera image arrives, so sim runs show no empty image panel.
    """
    views: list[rrb.View] = [
        rrb.TimeSeriesView(name="Force (N)", origin="/force"),
        rrb.TimeSeriesView(
            name="Displacement, perturbation (mm)",
            origin="/",
            contents=[f"+ /{DISPLACEMENT}", f"+ /{PERTURBATION}"],
        ),
        rrb.TimeSeriesView(name="Belief", origin=f"/{BELIEF}", contents=["+ $origin/**", f"- /{BELIEF_BARS}"]),
        rrb.BarChartView(name="Belief per concept (concept order)", origin=f"/{BELIEF_BARS}"),
    ]
    if camera:
        views.append(rrb.Spatial2DView(name="Camera: segmentation, tracked block (red)", origin=f"/{CAMERA}"))
    return rrb.Blueprint(
        rrb.Grid(*views),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SAMPLE_TIMELINE, state="collapsed", play_state="following"),
    )
