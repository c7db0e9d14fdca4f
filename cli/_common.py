"""What every CLI command shares: error handling, the console, --quiet."""

from __future__ import annotations

import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape

from workbench.errors import SettingError, WorkbenchError


@dataclass
class _State:
    debug: bool = False


STATE = _State()
# Markup is off, so user text (paths, names, messages such as "[[runs]] #1") prints as written.
# A styled line passes markup=True and puts every piece of user text through `plain`.
console = Console(stderr=False, highlight=False, soft_wrap=True, markup=False)
err_console = Console(stderr=True, highlight=False, markup=False)

QUIET_OPTION = typer.Option(False, "--quiet", "-q", help="No progress bars, only the summary.")
CAMPAIGN_DRIVER_OPTION = typer.Option(
    None,
    "--driver",
    help="The system under test: drives every run whose [[runs]] table names no driver of its "
    "own, instead of the campaign's top-level driver ('expert' or a model path, resolved like "
    "the file's).",
)
ONLINE_THREADS_OPTION = typer.Option(
    1,
    "--threads",
    help="torch CPU threads of the driving model and the monitor (batch 1: one is fastest, and "
    "holds up next to other busy processes; a model-driven log is the same byte for byte only "
    "with the same thread count).",
)


def plain(value: object) -> str:
    """``value`` as text that a styled (``markup=True``) line prints as written: rich would take
    ``[[runs]]`` or ``[bold]`` in a path, a name or a message for markup."""
    return escape(str(value))


# The flag of a library setting whose name is not the flag's (``--`` + the name with dashes);
# a command whose flag for a setting differs from these passes its own (``guarded(flags=...)``).
FLAGS: dict[str, str] = {
    "out_dir": "--out",
    "grpc_port": "--port",
    "session_gap_s": "--session-gap",
}
MONITOR_FLAGS = {"scorer": "--monitor", "method": "--calibration-method", "mode": "--failsafe"}


def flag(setting: str, flags: Mapping[str, str] | None = None) -> str:
    """The flag that sets the library setting ``setting`` (``jobs`` -> ``--jobs``)."""
    found = (flags or {}).get(setting) or FLAGS.get(setting)
    return found or "--" + setting.replace("_", "-")


def message(error: WorkbenchError, flags: Mapping[str, str] | None = None) -> str:
    """The text of a library error for the command line: settings named by their flags."""
    if isinstance(error, SettingError):
        return error.render(lambda setting: flag(setting, flags))
    return str(error)


def fail(error: WorkbenchError, flags: Mapping[str, str] | None = None) -> None:
    """Print a library error the way the CLI promises: one message, no traceback unless --debug."""
    if STATE.debug:
        traceback.print_exception(error)
    text = plain(message(error, flags))
    err_console.print(f"[bold red]error:[/] {text}", markup=True, soft_wrap=True)
    raise typer.Exit(code=error.exit_code)


def run(app: typer.Typer, args: list[str] | None = None) -> int:
    """Run the app and turn :class:`WorkbenchError` into an exit code (1, or 2 for usage)."""
    try:
        # Without standalone mode click returns the code of a typer.Exit instead of raising it.
        code = app(args=args, standalone_mode=False)
        return code if isinstance(code, int) else 0
    except WorkbenchError as error:
        if STATE.debug:
            traceback.print_exception(error)
        err_console.print(f"error: {message(error)}", soft_wrap=True)
        return error.exit_code
    except typer.Exit as exit_:
        return exit_.exit_code
    except typer.Abort:
        err_console.print("aborted")
        return 130
    except Exception as error:
        # click's usage errors carry their own exit code (2)
        code = getattr(error, "exit_code", None)
        if code is not None and hasattr(error, "show"):
            error.show()
            return int(code)
        if STATE.debug:
            traceback.print_exception(error)
        else:
            err_console.print(f"error: {type(error).__name__}: {error}", soft_wrap=True)
        return 1


def guarded(func: Any = None, *, flags: Mapping[str, str] | None = None) -> Any:
    """Decorator for command bodies: WorkbenchError -> message + exit code (also under
    CliRunner); ``@guarded(flags={setting: flag})`` names the command's own flags of settings.
    """
    import functools

    def decorate(body: Any) -> Any:
        @functools.wraps(body)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                _check_path_names([*args, *kwargs.values()])
                return body(*args, **kwargs)
            except WorkbenchError as error:
                fail(error, flags)

        return wrapper

    return decorate if func is None else decorate(func)


def _check_path_names(values: list[Any]) -> None:
    """Refuse a path argument whose name is not valid UTF-8: logs, tables and reports record
    paths as UTF-8 text, so it would fail later, mid-run, with an encoding error.

    Raises:
        UsageError: naming the path with its odd bytes escaped (``run\\xff``).
    """
    from workbench.errors import UsageError

    for value in values:
        for item in value if isinstance(value, list | tuple) else [value]:
            if not isinstance(item, PurePath):
                continue
            text = str(item)
            try:
                text.encode("utf-8")
            except UnicodeEncodeError:
                shown = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
                raise UsageError(
                    f"{shown}: the name is not valid UTF-8 (logs, tables and reports record "
                    "paths as text); rename it"
                ) from None


def parse_float_list(text: str, option: str) -> list[float]:
    """``"0.95,0.99"`` -> ``[0.95, 0.99]`` with an error naming the option."""
    from workbench.errors import UsageError

    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{option}: expected comma-separated numbers, got '{text}'") from None


def print_wide(renderable: Any, width: int = 170) -> None:
    """Print a wide table whole when the output is not a terminal (a file or pipe has no width of
    its own; rich would squeeze it into 80 columns)."""
    if console.is_terminal:
        console.print(renderable)
        return
    previous = console.width
    console.width = max(previous, width)
    try:
        console.print(renderable)
    finally:
        console.width = previous


def failure_count(failures: int | None) -> str:
    """``"3 failures"``, or what a log without ``/track/off_track`` means: not zero failures."""
    if failures is None:
        return "no off-track channel (failures unknown)"
    return f"{failures} failures"
