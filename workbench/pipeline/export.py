"""``export onnx``: the project's torch driving models as ONNX models with JSON sidecars."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.errors import ConfigError, ModelError, no_such
from workbench.io.atomic import guard_overwrite, prepare_target, sha256_file
from workbench.progress import progress_bar


@dataclass(frozen=True)
class ExportedMember:
    """One exported network: its checkpoint, the ``.onnx`` written, and the largest difference
    between onnxruntime's and torch's predictions on the test frames."""

    checkpoint: Path
    onnx: Path
    difference: float


def export_onnx(
    model: str | Path, out_dir: str | Path, *, force: bool = False, quiet: bool = False
) -> list[ExportedMember]:
    """Export a DAVE-2 checkpoint, or each member of an ensemble folder, into ``out_dir``
    (``NAME.onnx`` beside ``NAME.json``, the member's file name). ``model`` is resolved as a
    scorer's (``sample:dave2-de5``, a path).

    Raises:
        ModelError: no such model, not a DAVE-2, or an export that differs from torch.
        SettingError: an output exists without ``force``, or would replace an input (a model card
            of the same name when ``out_dir`` is the ensemble's own folder).
    """
    from workbench.models.checkpoints import card_path, ensemble_members, load_checkpoint
    from workbench.models.dave2 import Dave2
    from workbench.models.onnx_export import dave2_sidecar, export_dave2
    from workbench.resources import portable_model_name, resolve_model

    source = resolve_model(model)
    if not source.exists() and not source.with_suffix(".safetensors").exists():
        raise ModelError(no_such(source, "DAVE-2 checkpoint or ensemble folder"))
    members = ensemble_members(source)
    target = Path(out_dir)
    prepare_target(target, folder=True)
    inputs = [*members, *(card_path(m) for m in members)]
    plans = []
    for member in members:
        onnx = target / member.with_suffix(".onnx").name
        for path in (onnx, onnx.with_suffix(".json")):
            guard_overwrite(path, inputs, force=force)
        plans.append((member, onnx))
    exported = []
    with progress_bar(len(plans), "export onnx", quiet=quiet) as advance:
        for member, onnx in plans:
            network, _card = load_checkpoint(member, expect="dave2")
            if not isinstance(network, Dave2):
                raise ConfigError(f"{member}: not a DAVE-2 network")
            sidecar = dave2_sidecar(portable_model_name(member, None), sha256_file(member))
            exported.append(ExportedMember(member, onnx, export_dave2(network, onnx, sidecar)))
            advance(1)
    return exported
