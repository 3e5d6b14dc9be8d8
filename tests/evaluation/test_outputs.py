"""The report folder is built aside and swapped in whole."""

from __future__ import annotations

from dogzilla_gait.evaluation import outputs


def test_replace_dir_swaps_in_the_new_folder_and_leaves_nothing_else(tmp_path):
    old = tmp_path / "rep"
    old.mkdir()
    (old / "stale.png").write_text("old")
    new = outputs.make_work_dir(old, None)
    (new / "report.html").write_text("new")
    outputs.replace_dir(new, old)
    assert [p.name for p in old.iterdir()] == ["report.html"]
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]
