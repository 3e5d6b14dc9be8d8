"""The one text-table formatter: aligned columns, '-' for a missing value, text printed as is."""

from __future__ import annotations

from dogzilla_gait.tables import Column, format_table

COLUMNS = (
    Column("name", "name", left=True),
    Column("margin mm", "margin_m", "{:.1f}", 1000.0),
    Column("falls", lambda row: row["stats"]["falls"]),
)


def test_rows_align_under_their_headers():
    rows = [
        {"name": "thesis gait", "margin_m": 0.0175, "stats": {"falls": 0}},
        {"name": "[cmaes]", "margin_m": None, "stats": {"falls": 12}},
    ]
    lines = format_table(rows, COLUMNS).splitlines()
    header, body = lines[0], [line for line in lines[1:] if set(line) != {"─"}]
    assert header.split() == ["name", "margin", "mm", "falls"]
    assert body[0].split() == ["thesis", "gait", "17.5", "0"]
    assert body[1].split() == ["[cmaes]", "-", "12"]  # not rich markup; None is "-"
    # numbers right-aligned under their header, text left-aligned
    for line in body:
        assert line.index(line.split()[-1]) + len(line.split()[-1]) == header.index("falls") + 5
    assert body[1].startswith("[cmaes]") and header.startswith("name")
