"""Two runs of one spec as one rerun recording, side by side (``workbench view --pair``).

A fail-safe study records every run twice (``baseline/`` with the monitor watching,
``failsafe/`` with it acting); two drivers on one spec make a pair too. Each run is logged under
its own entity root by the same code as a single run (:func:`workbench.viz.recording.log_simulation`
through a :class:`~workbench.viz.recording.SimulationSink`); aligned by distance, every series
also goes on a ``distance_cm`` timeline (distance driven), on which both runs pass the same bend
at the same point however the fail-safe slowed one of them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from workbench.io import channels
from workbench.io.frame_table import FrameTable
from workbench.viz.sink import DISTANCE, TIME, SimulationSink
from workbench.viz.timeline import odometer_m

if TYPE_CHECKING:
    import rerun.blueprint as rrb

SECOND_RUN_TINT = 0.45
"""How much lighter the second run's series are drawn, so the two stay apart on shared plots."""


@dataclass(frozen=True)
class PairLayout:
    """How a pair is logged: the recording's name, each run's ``(entity root, title)``, a
    stream wrapper per run (same order as the tables) and the blueprint."""

    name: str
    sides: list[tuple[str, str]]
    sinks: list[Callable[[Any], SimulationSink]]
    blueprint: Any


def pair_sides(names: list[str], folders: list[str]) -> list[tuple[str, str]]:
    """``(entity root, title)`` of the two runs of a pair, left to right.

    Titled by their simulation names when these differ, else by the folders the logs are in
    (the ``baseline`` and ``failsafe`` arms of a fail-safe study hold runs of the same name),
    else ``A`` and ``B``. The root is the title made a valid entity-path part.
    """
    for titles in (names, folders, ["A", "B"]):
        roots = [re.sub(r"[^A-Za-z0-9_-]", "_", t) or "_" for t in titles]
        if len(set(roots)) == len(roots):
            return list(zip(roots, titles, strict=True))
    raise AssertionError("unreachable: A and B differ")


def pair_layout(
    tables: list[FrameTable], folders: list[str], labels: list[str], align: str
) -> PairLayout:
    """The layout of the pair ``tables`` (logs in ``folders``), aligned by ``distance`` or
    ``time``.

    Raises:
        ConfigError: aligned by distance, a log has no ``/vehicle/speed`` (names the log).
    """
    from workbench.errors import ConfigError

    sides = pair_sides([t.simulation.name for t in tables], folders)
    sinks = []
    for i, ((root, title), table) in enumerate(zip(sides, tables, strict=True)):
        distance = None
        if align == "distance":
            speed = table.df[channels.SPEED_COLUMN].cast(pl.Float64).fill_null(np.nan).to_numpy()
            try:
                distance = odometer_m(table.df[channels.T_NS].to_numpy(), speed)
            except ConfigError as error:
                raise ConfigError(f"{table.path}: {error}") from None

        def sink(
            rec: Any,
            root: str = root,
            title: str = title,
            distance: Any = distance,
            tint: float = SECOND_RUN_TINT * i,
        ) -> SimulationSink:
            return SimulationSink(rec, root, distance, legend=f"{title}: ", tint=tint)

        sinks.append(sink)
    name = " | ".join(title for _root, title in sides)
    blueprint = build_pair_blueprint(sides, labels, DISTANCE if align == "distance" else TIME)
    return PairLayout(name, sides, sinks, blueprint)


def build_pair_blueprint(
    sides: list[tuple[str, str]],
    labels: list[str],
    timeline: str = DISTANCE,
) -> rrb.Blueprint:
    """The layout of ``view --pair``: both cameras side by side on top; below, one plot per
    scorer with both runs' scores, thresholds and alarms, then steering and CTE of both, the
    state lanes (off track, detection windows, alarms, fail-safe) of both, and the event logs.

    Args:
        sides: ``(entity root, title)`` of each run, left to right.
        labels: scorer labels present in either run.
        timeline: the timeline the time panel starts on (``distance_cm`` or ``time``).
    """
    import rerun.blueprint as rrb

    legend = rrb.PlotLegend(corner=rrb.Corner2D.LeftTop)
    roots = [root for root, _title in sides]

    def both(path: str) -> list[str]:
        return [f"/{root}/{path}/**" for root in roots]

    cameras = rrb.Horizontal(
        *(
            rrb.Spatial2DView(origin=f"/{root}/camera", name=f"{title}: camera")
            for root, title in sides
        )
    )
    plots = [
        rrb.TimeSeriesView(
            origin="/",
            contents=both(f"scores/{label}"),
            name=f"{label}: both runs",
            plot_legend=legend,
        )
        for label in labels
    ]
    plots += [
        rrb.TimeSeriesView(
            origin="/", contents=both("driving/steering"), name="steering", plot_legend=legend
        ),
        rrb.TimeSeriesView(
            origin="/", contents=both("driving/cte"), name="cross-track error", plot_legend=legend
        ),
    ]
    states = rrb.StateTimelineView(
        origin="/", contents=both("timeline"), name="off track · windows · alarms · fail-safe"
    )
    logs = rrb.Tabs(
        *(
            rrb.TextLogView(origin=f"/{root}/events", name=f"{title}: events")
            for root, title in sides
        ),
        *(
            rrb.TextDocumentView(origin=f"/{root}/info", name=f"{title}: run")
            for root, title in sides
        ),
    )
    lower = rrb.Horizontal(
        rrb.Vertical(*plots, states, row_shares=[2] * len(plots) + [3]),
        logs,
        column_shares=[3, 1],
    )
    return rrb.Blueprint(
        rrb.Vertical(cameras, lower, row_shares=[2, 3]),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
        rrb.SelectionPanel(expanded=False),
        rrb.BlueprintPanel(expanded=False),
        collapse_panels=False,
    )
