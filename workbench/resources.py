"""Where the data that ships with the tool is found: the JSON Schemas, the sample logs and the
models in ``sample_logs/models/``.

``schemas/`` and ``sample_logs/`` stay at the top of the repository (the single source of
truth); pyproject.toml installs them as package data inside the ``workbench`` package, so an
installed wheel holds ``workbench/schemas/`` and ``workbench/sample_logs/``. Both are found
through :mod:`importlib.resources` from the ``workbench`` package: inside it (an installed
wheel), else beside it (a source checkout, editable install included).

Shipped models are named ``sample:NAME`` (``sample:dave2-de5``: a path inside
``sample_logs/models/``); derived logs record that name with the file's sha256, so a record does
not depend on where the tool is installed.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from workbench.errors import ModelError, PackageDataError

SCHEMAS = "schemas"
SAMPLE_LOGS = "sample_logs"
SAMPLE_SCHEME = "sample:"
# Trained baseline models that cannot ship (SelfOracle's VAE is 157 MB) have one home, relative
# to the current folder: `workbench train selforacle` writes there by default, and the
# `selforacle` scorer looks there by default.
TRAINED_MODELS = "models"
SELFORACLE_MODEL = f"{TRAINED_MODELS}/selforacle.safetensors"
# the single-pass predictors' files (`workbench train laplace|feature-knn`), and the driving
# model they approximate by default: the shipped DE5's first member, to compare with DE5
LAPLACE_MODEL = f"{TRAINED_MODELS}/laplace.safetensors"
FEATURE_KNN_MODEL = f"{TRAINED_MODELS}/feature_knn.safetensors"
SINGLE_PASS_DRIVER = "sample_logs/models/dave2-de5/member_00.safetensors"
_MODELS = "models"
_WEIGHTS = ".safetensors"


def package_root() -> Path:
    """The folder of the ``workbench`` package (site-packages/workbench, or the checkout's)."""
    root = resources.files("workbench")
    if not isinstance(root, Path):  # a zip import: the scorers need real files
        raise PackageDataError(
            f"workbench is imported from {root}; install it unpacked (pip or pipx)"
        )
    return root


def data_folder(name: str) -> Path:
    """The shipped folder ``name`` (``schemas`` or ``sample_logs``).

    Raises:
        PackageDataError: neither the package data nor a checkout's top-level folder exists.
    """
    package = package_root()
    if (package / name).is_dir():
        return package / name
    # a checkout: pyproject.toml maps the top-level folder into the package when it builds
    if (package.parent / name).is_dir() and (package.parent / "pyproject.toml").is_file():
        return package.parent / name
    raise PackageDataError(
        f"no '{name}' folder: neither {package / name} (package data of an installed wheel) nor "
        f"{package.parent / name} (a source checkout); reinstall the workbench"
    )


def schemas_dir() -> Path:
    """The folder of the JSON Schemas (``schemas/*.json``)."""
    return data_folder(SCHEMAS)


def sample_logs_dir() -> Path:
    """The folder of the shipped sample logs (``*.mcap``, ``udacity-example/``, ``models/``)."""
    return data_folder(SAMPLE_LOGS)


def shipped_models_dir() -> Path:
    """The folder of the shipped models (``sample_logs/models``), what ``sample:NAME`` names."""
    return sample_logs_dir() / _MODELS


def _exists(path: Path) -> bool:
    # a checkpoint may be named without its suffix (``sample:dave2-mcd``)
    return path.exists() or path.with_suffix(_WEIGHTS).exists()


def resolve_model(text: str | Path, root: Path | None = None) -> Path:
    """The file or folder a model path of a scorer config (or a ``--driver``) names.

    - ``sample:NAME``: ``NAME`` inside the shipped models (an error lists them when absent);
    - an absolute path: itself;
    - a relative path with an explicit ``root``: ``root / path``, nothing else;
    - a relative path without ``root``: the shipped file when the path names one
      (``sample_logs/models/dave2-de5`` works from any folder and installation), else the path
      from the current folder.

    Whether the result exists is the caller's business (it knows which command makes it).
    """
    path = Path(str(text))
    if str(text).startswith(SAMPLE_SCHEME):
        return _shipped_model(str(text)[len(SAMPLE_SCHEME) :])
    if path.is_absolute():
        return path
    if root is not None:
        return Path(root) / path
    return shipped_model(path) or Path.cwd() / path


def shipped_model(text: str | Path) -> Path | None:
    """The shipped file or folder ``text`` names: ``sample:NAME`` (a :class:`ModelError` lists
    the shipped models when there is none of that name), or a relative ``sample_logs/...`` path
    of a shipped file; None for any other path."""
    raw = str(text)
    if raw.startswith(SAMPLE_SCHEME):
        return _shipped_model(raw[len(SAMPLE_SCHEME) :])
    path = Path(raw)
    if path.is_absolute() or path.parts[:1] != (SAMPLE_LOGS,):
        return None
    try:
        shipped = sample_logs_dir().joinpath(*path.parts[1:])
    except PackageDataError:  # no shipped data at all (a checkout that never generated it)
        return None
    return shipped if _exists(shipped) else None


def _shipped_model(name: str) -> Path:
    models = shipped_models_dir()
    path = models / name
    if not name or Path(name).is_absolute() or ".." in Path(name).parts or not _exists(path):
        raise ModelError(
            f"'{SAMPLE_SCHEME}{name}': no such shipped model in {models} "
            f"(shipped: {', '.join(shipped_model_names()) or 'none'})"
        )
    return path


def portable_model_name(path: Path, root: Path | None = None) -> str:
    """How a derived log records a model file: ``sample:NAME`` for a shipped one (the same for
    every installation), else relative to ``root`` (or the current folder) where possible, else
    the absolute path."""
    resolved = Path(path).resolve()
    try:
        inside = resolved.relative_to(shipped_models_dir().resolve())
    except (ValueError, PackageDataError):
        pass
    else:
        return SAMPLE_SCHEME + inside.as_posix()
    base = Path(root) if root is not None else Path.cwd()
    try:
        return resolved.relative_to(base.resolve()).as_posix()
    except ValueError:
        return str(resolved)


def shipped_model_names() -> list[str]:
    """``sample:NAME`` of every shipped model: ensemble folders and the checkpoints outside
    them (a member stays addressable too: ``sample:dave2-de5/member_00``)."""
    models = shipped_models_dir()
    if not models.is_dir():
        return []
    ensembles = {e.parent for e in models.rglob("ensemble.json")}
    singles = {w.with_suffix("") for w in models.rglob(f"*{_WEIGHTS}") if w.parent not in ensembles}
    names = (p.relative_to(models) for p in ensembles | singles)
    shown = (n for n in names if not any(part.startswith(".") for part in n.parts))  # temp files
    return sorted(SAMPLE_SCHEME + n.as_posix() for n in shown)


def installation() -> dict[str, Any]:
    """Where this installation finds its data (what ``workbench info`` prints without a log)."""
    from workbench import __version__

    package = package_root()
    schemas = schemas_dir()
    try:
        samples: Path | None = sample_logs_dir()
    except PackageDataError:  # a checkout whose sample_logs/ was never generated
        samples = None
    logs = sorted(p.name for p in samples.glob("*.mcap")) if samples is not None else []
    return {
        "version": __version__,
        "package": str(package),
        "layout": "installed" if schemas.parent == package else "source checkout",
        "schemas": str(schemas),
        "schema_names": sorted(p.stem for p in schemas.glob("*.json")),
        "sample_logs": None if samples is None else str(samples),
        "sample_log_names": logs,
        "shipped_models": shipped_model_names() if samples is not None else [],
    }
