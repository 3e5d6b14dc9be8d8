"""Gait files: round trip, the shipped thesis gait, validation that names the key, atomic writes."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.errors import ArtifactError, DogzillaError, ParameterError
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import (
    GaitFile,
    gait_file_from_dict,
    load_gait_file,
    model_hash,
    save_gait_file,
)

THESIS_JSON = Path(__file__).resolve().parents[2] / "configs" / "gaits" / "thesis.json"

GOOD = {
    "schema_version": 1,
    "kind": "dogzilla-gait/gait",
    "xs_mm": -30.0,
    "xg_mm": 30.0,
    "zm_mm": 12.0,
    "beta": 0.8,
    "period_s": 2.0,
}


def _table_file() -> GaitFile:
    slow = GaitParams(xs_mm=-10, xg_mm=10, beta=0.85, period_s=3.0)
    fast = GaitParams(xs_mm=-30, xg_mm=30, beta=0.8, period_s=1.0, shape="ellipse")
    return GaitFile(
        params=slow,
        model_hash="0123456789abcdef",
        sample_period_s=0.02,
        target_speed_mps=0.05,
        per_speed=((0.05, slow), (0.1, fast)),
        source="test",
        metadata={"seed": 3, "metrics": {"speed": 0.049}},
    )


def test_round_trip(tmp_path):
    gait = _table_file()
    path = save_gait_file(tmp_path / "g.json", gait)
    loaded = load_gait_file(path)
    assert loaded == gait
    assert loaded.speeds == [0.05, 0.1]
    assert loaded.params_for_speed(0.09).shape == "ellipse"
    assert loaded.params_for_speed(None) == gait.params
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == 1 and doc["kind"] == "dogzilla-gait/gait"
    assert doc["xs_mm"] == -10 and doc["per_speed"][1]["target_speed_mps"] == 0.1


def test_a_table_is_sorted_by_speed():
    doc = dict(GOOD, per_speed=[dict(GOOD, target_speed_mps=0.2), dict(GOOD, target_speed_mps=0.1)])
    for entry in doc["per_speed"]:
        del entry["schema_version"], entry["kind"]
    assert gait_file_from_dict(doc).speeds == [0.1, 0.2]


def test_the_shipped_thesis_gait_loads():
    gait = load_gait_file(THESIS_JSON)
    p = gait.params
    # thesis listing 10: cycle 4 s, β = 3/4, 15 mm lift, 34 ms samples; Xg clamped to 35 mm
    assert (p.xs_mm, p.xg_mm, p.ys_mm, p.yg_mm) == (-35.0, 35.0, 0.0, 0.0)
    assert (p.zn_mm, p.zm_mm, p.beta, p.period_s) == (105.0, 15.0, 0.75, 4.0)
    assert (p.gait, p.shape) == ("continuous", "rectangle")
    assert gait.sample_period_s == 0.034
    assert gait.model_hash is None


def test_defaults_of_optional_fields():
    gait = gait_file_from_dict(dict(GOOD))
    assert gait.params.zn_mm == 105.0 and gait.params.ys_mm == 0.0
    assert gait.sample_period_s == 0.034 and gait.per_speed == () and gait.speeds == []


# A valid table row; json.dumps writes NaN and Infinity, which json.loads reads back.
TABLE_ROW = {"target_speed_mps": 0.1, "xs_mm": -10.0, "xg_mm": 10.0, "zm_mm": 15.0,
             "beta": 0.75, "period_s": 2.0}  # fmt: skip


@pytest.mark.parametrize(
    "change, error, named",
    [
        ({"speed": 1.0}, ArtifactError, "'speed'"),
        ({"schema_version": 2}, ArtifactError, "schema_version"),
        ({"schema_version": None}, ArtifactError, "schema_version"),
        ({"kind": "dogzilla-gait/run"}, ArtifactError, "kind"),
        ({"beta": 0.99}, ParameterError, "beta"),
        ({"xs_mm": -50.0}, ParameterError, "xs_mm"),
        ({"zn_mm": 120.0}, ParameterError, "zn_mm"),
        ({"period_s": "fast"}, ParameterError, "period_s"),
        ({"gait": "trot"}, ParameterError, "gait"),
        ({"sample_period_s": 0.0}, ParameterError, "sample_period_s"),
        ({"sample_period_s": "x"}, ArtifactError, "sample_period_s"),
        ({"target_speed_mps": "x"}, ArtifactError, "target_speed_mps"),
        ({"target_speed_mps": float("nan")}, ParameterError, "target_speed_mps = nan"),
        ({"target_speed_mps": -0.1}, ParameterError, "target_speed_mps = -0.1"),
        (
            {"per_speed": [{**TABLE_ROW, "target_speed_mps": float("nan")}]},
            ParameterError,
            r"per_speed\[0\]: target_speed_mps = nan",
        ),
        (
            {"per_speed": [{**TABLE_ROW, "target_speed_mps": float("inf")}]},
            ParameterError,
            r"per_speed\[0\]: target_speed_mps = inf",
        ),
        (
            {"per_speed": [dict(TABLE_ROW), dict(TABLE_ROW, xs_mm=-20.0)]},
            ArtifactError,
            "two rows for target_speed_mps = 0.1",
        ),
        ({"model_hash": 5}, ArtifactError, "model_hash"),
        ({"metadata": [1]}, ArtifactError, "metadata"),
        ({"per_speed": {"a": 1}}, ArtifactError, "per_speed"),
        ({"per_speed": [{"xs_mm": 1}]}, ArtifactError, r"per_speed\[0\]"),
        ({"per_speed": [dict(GOOD, target_speed_mps=0.1)]}, ArtifactError, "'kind'"),
        ({"per_speed": [{"target_speed_mps": 0.1, "beta": 0.8}]}, ArtifactError, "'xs_mm'"),
    ],
)
def test_bad_documents_are_rejected_with_the_key_named(tmp_path, change, error, named):
    doc = dict(GOOD, **change)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(error, match=named) as info:
        load_gait_file(path)
    assert str(path) in info.value.cause  # the file is named too
    assert isinstance(info.value, DogzillaError) and info.value.fix


@pytest.mark.parametrize("missing", ["xs_mm", "xg_mm", "zm_mm", "beta", "period_s"])
def test_a_missing_parameter_is_named(missing):
    doc = dict(GOOD)
    del doc[missing]
    with pytest.raises(ArtifactError, match=f"missing gait parameter '{missing}'"):
        gait_file_from_dict(doc)


def test_unreadable_files(tmp_path):
    with pytest.raises(ArtifactError, match="cannot read"):
        load_gait_file(tmp_path / "nope.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ArtifactError, match="not valid JSON"):
        load_gait_file(tmp_path / "broken.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ArtifactError, match="JSON object"):
        load_gait_file(tmp_path / "list.json")


def test_atomic_write_refuses_to_overwrite(tmp_path):
    path = tmp_path / "sub" / "g.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(ArtifactError, match="exists already"):
        write_json_atomic(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 1}
    with pytest.raises(ArtifactError):
        save_gait_file(path, _table_file())
    write_json_atomic(path, {"a": 3}, overwrite=True)
    assert json.loads(path.read_text()) == {"a": 3}
    assert sorted(p.name for p in path.parent.iterdir()) == ["g.json"]  # no temp files


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = tmp_path / "g.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": object()}, overwrite=True)  # not serialisable
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["g.json"]


def test_model_hash(tmp_path):
    model = tmp_path / "model.xml"
    model.write_bytes(b"abc")
    assert model_hash(model) == "ba7816bf8f01cfea"  # SHA-256("abc"), FIPS 180-2 example
    with pytest.raises(ArtifactError, match="cannot read the robot model"):
        model_hash(tmp_path / "missing.xml")


def test_atomic_write_gives_the_usual_file_mode(tmp_path):
    old = os.umask(0o022)
    try:
        path = write_json_atomic(tmp_path / "g.json", {"a": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # like open(): 0666 minus the umask
