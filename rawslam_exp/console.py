"""One shared rich console (progress bars and the config tree write through it) and the one progress-bar
factory every loop uses."""
from __future__ import annotations

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn)
from rich.text import Text

console = Console(stderr=True, highlight=False)


class FrameRateColumn(ProgressColumn):
    """Frames per second as the mean since the start (rich's windowed speed jumps when workers finish together)."""

    def render(self, task) -> Text:
        rate = task.completed / task.elapsed if task.elapsed and task.completed else None
        return Text(f"{rate:.1f} frames/s" if rate else "– frames/s")


def progress_bar(*columns: ProgressColumn | str, enabled: bool = True, elapsed: bool = False) -> Progress:
    """A progress bar on the shared console: ``description  bar  done/total  <columns>  [elapsed eta] remaining``.

    ``columns`` go between the count and the remaining time (e.g. ``FrameRateColumn()`` or
    ``TextColumn("{task.fields[info]}")``); ``elapsed`` adds the elapsed time; ``enabled=False`` gives a bar
    that draws nothing."""
    timing = [TimeElapsedColumn(), TextColumn("eta")] if elapsed else []
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), *columns,
                    *timing, TimeRemainingColumn(), console=console, disable=not enabled)
