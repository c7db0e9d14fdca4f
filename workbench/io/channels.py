"""Topic names, schema names and the frame-table columns of the channels: the one place they are
spelled (the frame table's own columns are the contract's, :mod:`workbench.contract`)."""

from __future__ import annotations

# the frame table's own columns and score-column rule (workbench.contract: the evaluation knows
# them without importing io), used here as channels.<name>
from workbench.contract import CONDITION_INTENSITY as CONDITION_INTENSITY
from workbench.contract import CONDITION_NAME as CONDITION_NAME
from workbench.contract import CTE_COLUMN as CTE_COLUMN
from workbench.contract import FRAME as FRAME
from workbench.contract import OFF_TRACK_COLUMN as OFF_TRACK_COLUMN
from workbench.contract import SCORE_PREFIX as SCORE_PREFIX
from workbench.contract import T_NS as T_NS
from workbench.contract import score_column as score_column
from workbench.contract import score_labels as score_labels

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
# the JSON schemas a log embeds (the writer) and the only ones it may hold (the reader)
JSON_SCHEMAS = (SCALAR_SCHEMA, FLAG_SCHEMA, CONDITION_SCHEMA, SCORE_SCHEMA)

# Metadata record names.
SIMULATION_METADATA = "simulation"
SCORER_METADATA_PREFIX = "scorer:"  # one record per scorer in a derived log: "scorer:<label>"
SOURCE_METADATA = "source"  # derived logs: the source log's sha256 and path
EPISODE_METADATA = "episode"  # simulated logs: the run's summary (frames, failures, |cte|)

# Frame-table columns of the scalar and flag channels (off_track and cte are the contract's).
STEERING_COLUMN = "steering"
THROTTLE_COLUMN = "throttle"
SPEED_COLUMN = "speed"
BRAKE_COLUMN = "brake"
LATERAL_SPEED_COLUMN = "lateral_speed"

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


def uncertainty_topic(label: str) -> str:
    """Topic of the uncertainty channel of one scorer, e.g. ``/uncertainty/de5``."""
    validate_label(label)
    return UNCERTAINTY_PREFIX + label


def attention_topic(label: str) -> str:
    """Topic of the attention-map image channel of one (ThirdEye) scorer."""
    validate_label(label)
    return ATTENTION_PREFIX + label


def validate_label(label: str) -> str:
    """Scorer labels become topic and column names: keep them to [A-Za-z0-9_.-]."""
    from workbench.names import validate_name

    return validate_name(label)
