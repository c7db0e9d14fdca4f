"""Progress reporting for long work: rich progress bars, silenced with ``quiet``.

Library functions take a ``quiet`` flag (or a :class:`Progress`-like callback) rather than
printing; this is the one place that builds the bar.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def progress_bar(
    total: int | None, description: str, *, quiet: bool = False
) -> Iterator[Callable[[int], None]]:
    """Yield ``advance(n)``; shows a rich bar on stderr unless ``quiet``."""
    if quiet:

        def nothing(n: int = 1) -> None:
            pass

        yield nothing
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), transient=False) as progress:
        # the description names the user's files: text, not markup (`runs/[a].mcap`)
        task = progress.add_task(escape(description), total=total)

        def advance(n: int = 1) -> None:
            progress.advance(task, n)

        yield advance
