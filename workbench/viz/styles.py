"""How a recording looks: the names, colours and markers of its series, its state lanes and the
``info`` document, all logged once as static data (see :mod:`workbench.viz.recording`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from workbench.io import channels

if TYPE_CHECKING:
    import rerun as rr

    from workbench.viz.recording import SimulationView
    from workbench.viz.timeline import Timeline, ViewConfig

ALARM_STATE = "alarm"
OFF_TRACK_STATE = "off track"

# Colours (RGBA) chosen to read on rerun's dark theme.
RED = (230, 60, 60, 255)
ORANGE = (255, 160, 40, 255)
YELLOW = (240, 220, 80, 255)
GREY = (170, 170, 170, 255)
BLUE = (90, 160, 255, 255)
GREEN = (90, 200, 120, 255)
SCORE_COLOURS = [
    (120, 200, 255, 255),
    (200, 140, 255, 255),
    (120, 230, 180, 255),
    (255, 200, 120, 255),
]


def tinted(colour: tuple[int, ...], fraction: float) -> tuple[int, ...]:
    """``colour`` (RGBA) blended towards white by ``fraction`` in [0, 1], alpha kept."""
    r, g, b, a = colour
    return (*(round(c + (255 - c) * fraction) for c in (r, g, b)), a)


def window_state(config: ViewConfig) -> str:
    """The state (and legend) of the detection-window lane, e.g. ``3-1 s before failure``."""
    return f"{config.ttf_max_s:g}-{config.ttf_min_s:g} s before failure"


def log_series_styles(
    rec: rr.RecordingStream,
    view: SimulationView,
    config: ViewConfig,
    half_width: float,
    half_width_source: str,
    *,
    legend: str = "",
    tint: float = 0.0,
) -> None:
    """Names, colours and markers of every series, logged once as static data.

    ``legend`` starts every series name (the side of a pair, e.g. ``"baseline: "``) and ``tint``
    blends every colour towards white by that fraction, so two runs on one plot stay apart.
    """
    import rerun as rr

    def line(path: str, name: str, colour: tuple[int, ...], width: float = 1.5) -> None:
        rec.log(
            path,
            rr.SeriesLines(names=legend + name, colors=tinted(colour, tint), widths=width),
            static=True,
        )

    def points(path: str, name: str, colour: tuple[int, ...], marker: str, size: float) -> None:
        rec.log(
            path,
            rr.SeriesPoints(
                names=legend + name,
                colors=tinted(colour, tint),
                markers=marker,
                marker_sizes=size,
            ),
            static=True,
        )

    for label in view.attention:
        # Attention is drawn over the frame; opacity and draw order are per entity, set once.
        rec.log(
            f"camera/attention/{label}",
            rr.EncodedImage.from_fields(opacity=config.attention_opacity, draw_order=1.0),
            static=True,
        )
    line("driving/steering/applied", "steering applied", BLUE)
    _log_score_styles(rec, view, config, line, points)
    line("driving/cte/cte", "CTE (m)", GREEN)
    edge = f"road edge ±{half_width:g} m ({half_width_source})"
    line("driving/cte/left_edge", edge, GREY, 1.0)
    line("driving/cte/right_edge", edge, GREY, 1.0)
    points("driving/cte/off_track", "off track", RED, "Circle", 2.0)
    line("driving/cte/lateral_speed", "lateral speed (m/s; a slide)", ORANGE, 1.0)
    rec.log(
        "timeline/off_track",
        rr.StateConfiguration(values=[OFF_TRACK_STATE], colors=[RED]),
        static=True,
    )
    rec.log(
        "timeline/detection_window",
        rr.StateConfiguration(values=[window_state(config)], colors=[YELLOW]),
        static=True,
    )


def _log_score_styles(
    rec: rr.RecordingStream,
    view: SimulationView,
    config: ViewConfig,
    line: Callable[..., None],
    points: Callable[..., None],
) -> None:
    """Per scorer: its predicted steering, score, threshold, alarms and failure markers."""
    import rerun as rr

    columns = view.table.df.columns
    for i, label in enumerate(view.table.score_labels):
        colour = SCORE_COLOURS[i % len(SCORE_COLOURS)]
        if channels.score_column(label, "mean") in columns:
            line(f"driving/steering/{label}", f"steering predicted ({label} mean)", colour, 1.0)
        line(f"scores/{label}/score", f"{label} score", colour)
        threshold = view.thresholds.get(label)
        if threshold is not None:
            line(
                f"scores/{label}/threshold",
                f"threshold {threshold.value:.4g} (conf {config.confidence:g})",
                RED,
                1.0,
            )
            points(f"scores/{label}/alarms", "alarm (score >= threshold)", ORANGE, "Circle", 2.5)
            rec.log(
                f"timeline/alarm/{label}",
                rr.StateConfiguration(
                    values=[ALARM_STATE], labels=[f"{label} alarm"], colors=[ORANGE]
                ),
                static=True,
            )
        points(f"scores/{label}/failures", "failure onset", RED, "Cross", 6.0)


def log_info_document(
    rec: rr.RecordingStream,
    view: SimulationView,
    config: ViewConfig,
    timeline: Timeline,
    half_width: float,
    half_width_source: str,
) -> None:
    """The ``info`` document: simulation metadata, thresholds and their sources."""
    import rerun as rr

    info = view.table.simulation
    lines = [
        f"# {info.name}",
        "",
        f"- benchmark **{info.benchmark}**, role **{info.role}**, origin {info.origin}",
        f"- simulator {info.simulator or '-'}, track {info.track or '-'}, "
        f"condition {info.condition or '-'}",
        f"- driving model {info.driving_model or '-'}",
        f"- {view.table.n_frames} frames, {len(timeline.onsets)} failures",
        f"- road half-width {half_width:g} m ({half_width_source})",
        f"- detection windows: {config.ttf_max_s:g} to {config.ttf_min_s:g} s before each onset",
        "",
        f"## Thresholds (confidence {config.confidence:g})",
        "",
    ]
    labels = view.table.score_labels
    for label in labels:
        threshold = view.thresholds.get(label)
        described = (
            f"{threshold.value:.6g} ({threshold.source})"
            if threshold
            else "none (no calibration given)"
        )
        lines.append(f"- **{label}**: {described}")
    if not labels:
        lines.append("- no `/uncertainty/*` channel in this log")
    rec.log("info", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
