"""The ``workbench`` command line: a thin typer app over :mod:`workbench.pipeline`.

Each verb lives in its own module under ``cli/`` with a ``register(app)`` function, so that a
command is a few lines (parse, build a config, call the library, print) and adding one touches
one file.
"""

from __future__ import annotations

import sys

from workbench.threads import configure_openmp, keep_freed_memory

configure_openmp()  # before anything imports torch: OpenMP threads that sleep when they wait
keep_freed_memory()  # reuse freed tensor memory instead of faulting fresh pages in per batch

import typer  # noqa: E402

from . import _common  # noqa: E402

app = typer.Typer(
    name="workbench",
    help="Predict safety misbehaviours of self-driving systems from the uncertainty of the "
    "driving network.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks for errors."),
) -> None:
    _common.STATE.debug = debug


def _register_all() -> None:
    from . import (
        bench,
        demo,
        evaluate,
        export,
        info,
        ingest,
        samples,
        score,
        simulate,
        study,
        train,
        train_selforacle,
        train_single_pass,
        view,
    )

    for module in (
        ingest,
        info,
        simulate,
        study,
        train,
        train_selforacle,
        train_single_pass,
        score,
        evaluate,
        view,
        bench,
        demo,
        samples,
        export,
    ):
        module.register(app)


_register_all()


def main() -> None:
    """Console-script entry point."""
    sys.exit(_common.run(app))


if __name__ == "__main__":
    main()
