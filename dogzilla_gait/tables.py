"""The one text-table formatter of the PC side: rows of dicts, a tuple of columns, rich lays out.

``evaluate``, ``export`` and ``bench optimizers`` print their tables through
:func:`format_table`. The robot side (``deploy``) keeps a small one of its own, since rich
is not installed there.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence, Union

MISSING = "-"  # the cell of a value that is None (not measured, or not defined)


@dataclass(frozen=True)
class Column:
    """One column of a table.

    Attributes:
        title: the header.
        key: the row's key of the value, or a function ``row -> value``.
        fmt: ``str.format`` pattern of the value, e.g. ``"{:.3f}"``.
        scale: factor applied to a float before formatting (e.g. 1000 for m -> mm).
        left: left-align (text columns); numbers align right.
    """

    title: str
    key: Union[str, Callable[[Mapping[str, Any]], Any]]
    fmt: str = "{}"
    scale: float = 1.0
    left: bool = False

    def value(self, row: Mapping[str, Any]) -> Any:
        """The raw value of this column in ``row`` (None when absent)."""
        return self.key(row) if callable(self.key) else row.get(self.key)

    def cell(self, row: Mapping[str, Any]) -> str:
        """The formatted cell (:data:`MISSING` for a missing value)."""
        value = self.value(row)
        if value is None:
            return MISSING
        if isinstance(value, float):
            value = value * self.scale
        return self.fmt.format(value)


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column]) -> str:
    """The rows as an aligned plain-text table (no colour, no wrapping), one line per row."""
    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    for column in columns:
        table.add_column(
            Text(column.title), justify="left" if column.left else "right", no_wrap=True
        )
    for row in rows:
        # Text, not markup: a cell such as "[0.1, 0.2]" must print as it is.
        table.add_row(*(Text(column.cell(row)) for column in columns))
    buffer = io.StringIO()
    Console(file=buffer, width=10_000, color_system=None, highlight=False).print(table)
    lines = [line.rstrip() for line in buffer.getvalue().splitlines()]
    return "\n".join(line for line in lines if line)
