"""Topic names, schema names and frame-table column names: the one place they are spelled."""

from __future__ import annotations

CAMERA = "/camera/front"
STEERING = "/vehicle/steering"
THROTTLE = "/vehicle/throttle"
SPEED = "/vehicle/speed"
BRAKE = "/vehicle/brake"
LATERAL_SPEED = "/vehicle/lateral_speed"  # optional: simulators that model tyre slip
CTE = "/track/cte"
OFF_TRACK = "/track/off_track"
CONDITION = "/sim/condition"
UNCERTAINTY_PREFIX = "/uncertainty/"
ATTENTION_PREFIX = "/attention/"
MONITOR_PREFIX = "/monitor/"
# what the online monitor records as workbench.Flag: its alarm and the fail-safe's state
MONITOR_FLAGS = ("alarm", "failsafe")

# Schema names (the JSON Schema files in schemas/ are named after them).
SCALAR_SCHEMA = "workbench.Scalar"
FLAG_SCHEMA = "workbench.Flag"
CONDITION_SCHEMA = "workbench.Condition"
SCORE_SCHEMA = "workbench.Score"
IMAGE_SCHEMA = "foxglove.CompressedImage"

# Metadata record names.
SIMULATION_METADATA = "simulation"
SCORER_METADATA_PREFIX = "scorer:"  # one record per scorer in a derived log: "scorer:<label>"
SOURCE_METADATA = "source"  # derived logs: the source log's sha256 and path
EPISODE_METADATA = "episode"  # simulated logs: the run's summary (frames, failures, |cte|)

# Frame-table columns of the scalar and flag channels.
STEERING_COLUMN = "steering"
THROTTLE_COLUMN = "throttle"
SPEED_COLUMN = "speed"
BRAKE_COLUMN = "brake"
CTE_COLUMN = "cte"
LATERAL_SPEED_COLUMN = "lateral_speed"
OFF_TRACK_COLUMN = "off_track"

# Scalar topics and the frame-table column each one becomes.
SCALAR_COLUMNS: dict[str, str] = {
    STEERING: STEERING_COLUMN,
    THROTTLE: THROTTLE_COLUMN,
    SPEED: SPEED_COLUMN,
    BRAKE: BRAKE_COLUMN,
    CTE: CTE_COLUMN,
    LATERAL_SPEED: LATERAL_SPEED_COLUMN,
}
FLAG_COLUMNS: dict[str, str] = {OFF_TRACK: OFF_TRACK_COLUMN}

# Frame-table columns that are always present.
FRAME = "frame"
T_NS = "t_ns"
CONDITION_NAME = "condition"
CONDITION_INTENSITY = "condition_intensity"

SCORE_COLUMN_PREFIX = "score:"


def uncertainty_topic(label: str) -> str:
    """Topic of the uncertainty channel of one scorer, e.g. ``/uncertainty/de5``."""
    validate_label(label)
    return UNCERTAINTY_PREFIX + label


def attention_topic(label: str) -> str:
    """Topic of the attention-map image channel of one (ThirdEye) scorer."""
    validate_label(label)
    return ATTENTION_PREFIX + label


def score_column(label: str, field: str | None = None) -> str:
    """Frame-table column of a scorer's score (``score:de5``) or of another field of its
    messages (``score:de5:mean``)."""
    return (
        f"{SCORE_COLUMN_PREFIX}{label}"
        if field is None
        else f"{SCORE_COLUMN_PREFIX}{label}:{field}"
    )


def score_labels(columns: list[str] | tuple[str, ...]) -> list[str]:
    """The scorer labels whose score columns appear in ``columns``, in column order."""
    return [
        c[len(SCORE_COLUMN_PREFIX) :]
        for c in columns
        if c.startswith(SCORE_COLUMN_PREFIX) and ":" not in c[len(SCORE_COLUMN_PREFIX) :]
    ]


def validate_label(label: str) -> str:
    """Scorer labels become topic and column names: keep them to [A-Za-z0-9_.-]."""
    from workbench.names import validate_name

    return validate_name(label)
