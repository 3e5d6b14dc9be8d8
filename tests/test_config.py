"""config.py: YAML values checked against type hints, and the one-line errors of bad ones.

The schemas here are small dataclasses of this file, so every expected value and message
is written out by hand, independent of the project's config classes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Literal, Optional, Tuple, Union

import pytest

from dogzilla_gait.config import build, coerce, load_config
from dogzilla_gait.errors import ConfigError, ParameterError

WHERE = "configs/x.yaml"


@dataclasses.dataclass(frozen=True)
class Ranges:
    """A section with a check of its own (like DisturbanceRanges)."""

    speed_mps: Tuple[float, float] = (0.0, 0.1)
    weight: float = 1.0

    def __post_init__(self) -> None:
        if self.weight < 0:
            raise ParameterError(f"weight = {self.weight} must be >= 0", "give a weight >= 0")
        if self.speed_mps[0] > self.speed_mps[1]:
            raise ValueError("speed_mps must be [low, high]")


@dataclasses.dataclass(frozen=True)
class Space:
    low: Optional[float] = None
    high: Optional[float] = None


@dataclasses.dataclass(frozen=True)
class Needs:
    name: str
    count: int = 1


@dataclasses.dataclass(frozen=True)
class Top:
    seed: int = 0
    flag: bool = False
    rate: Union[float, str] = 0.1
    mode: Literal["walk", "trot"] = "walk"
    sizes: Tuple[int, ...] = (64, 64)
    box: Optional[Tuple[float, float, float]] = None
    names: List[str] = dataclasses.field(default_factory=list)
    ranges: Ranges = Ranges()
    maybe: Optional[Ranges] = None
    normalize: Union[bool, Ranges] = True
    space: Dict[str, Space] = dataclasses.field(default_factory=dict)
    boxes: Optional[Dict[str, Tuple[float, float]]] = None
    extra: Any = None


def error_of(data: Dict[str, Any], schema: type = Top) -> ConfigError:
    with pytest.raises(ConfigError) as caught:
        build(schema, data, WHERE)
    return caught.value


# --------------------------------------------------------------------------- values
def test_lists_become_tuples_and_ints_floats_where_the_hint_says_so():
    assert coerce([1, 2], Tuple[float, float], "k", WHERE) == (1.0, 2.0)
    assert [type(v) for v in coerce([1, 2.5], Tuple[float, ...], "k", WHERE)] == [float, float]
    assert coerce(3, float, "k", WHERE) == 3.0 and type(coerce(3, float, "k", WHERE)) is float
    assert coerce(["a", "b"], List[str], "k", WHERE) == ["a", "b"]
    assert coerce([7, "x", True], Tuple[Any, ...], "k", WHERE) == (7, "x", True)
    cfg = build(Top, {"sizes": [32], "box": [1, 0, 0.5]}, WHERE)
    assert cfg.sizes == (32,) and cfg.box == (1.0, 0.0, 0.5)
    assert type(cfg.box) is tuple and type(cfg.box[0]) is float


def test_sections_become_frozen_dataclasses_with_their_defaults():
    cfg = build(Top, {"ranges": {"speed_mps": [0, 1]}, "maybe": {"weight": 2}}, WHERE)
    assert cfg.ranges == Ranges(speed_mps=(0.0, 1.0), weight=1.0)
    assert cfg.maybe == Ranges(speed_mps=(0.0, 0.1), weight=2.0)
    assert cfg.seed == 0 and cfg.names == [] and cfg.space == {}
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ranges.weight = 3.0  # type: ignore[misc]
    given = Ranges(weight=5.0)
    assert coerce(given, Ranges, "ranges", WHERE) is given  # an instance is taken as it is


def test_optional_union_literal_and_mappings_of_sections():
    assert build(Top, {"box": None, "maybe": None}, WHERE).box is None
    assert build(Top, {"rate": 3}, WHERE).rate == 3.0
    assert build(Top, {"rate": "lin_3e-4"}, WHERE).rate == "lin_3e-4"
    assert build(Top, {"normalize": False}, WHERE).normalize is False
    assert build(Top, {"normalize": {"weight": 0}}, WHERE).normalize == Ranges(weight=0.0)
    assert build(Top, {"mode": "trot"}, WHERE).mode == "trot"
    space = build(Top, {"space": {"gamma": {"low": 0, "high": 1}}}, WHERE).space
    assert space == {"gamma": Space(low=0.0, high=1.0)}
    boxes = build(Top, {"boxes": {"xs_mm": [-35, 5]}}, WHERE).boxes
    assert boxes == {"xs_mm": (-35.0, 5.0)} and type(boxes["xs_mm"][0]) is float
    assert build(Top, {"extra": {"any": ["thing", 1]}}, WHERE).extra == {"any": ["thing", 1]}


# --------------------------------------------------------------------------- bools and numbers
@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("seed", True, "an integer"),  # a bool is not an int
        ("seed", 3.0, "an integer"),  # nor is a float with nothing after the point
        ("seed", "3", "an integer"),
        ("flag", 1, "true or false"),  # an int is not a bool
        ("flag", "yes", "true or false"),
        ("names", ["a", 3], "a string"),
    ],
)
def test_bools_numbers_and_strings_are_never_mixed(key, value, expected):
    err = error_of({key: value})
    bad = f"{key}[1]" if key == "names" else key
    shown = 3 if key == "names" else value
    assert err.cause == f"{WHERE}: {bad} = {shown!r} is not {expected}"
    assert err.fix == f"give {bad} as {expected}"


def test_true_for_a_number_is_refused_inside_sections_and_tuples():
    err = error_of({"ranges": {"weight": True}})
    assert err.cause == f"{WHERE}: ranges.weight = True is not a number"
    err = error_of({"ranges": {"speed_mps": [0.1, True]}})
    assert err.cause == f"{WHERE}: ranges.speed_mps[1] = True is not a number"


# --------------------------------------------------------------------------- errors
def test_the_key_is_a_dotted_path_with_list_indices():
    err = error_of({"maybe": {"speed_mps": [0.1, "x"]}})
    assert err.cause == f"{WHERE}: maybe.speed_mps[1] = 'x' is not a number"
    assert err.fix == "give maybe.speed_mps[1] as a number"
    err = error_of({"space": {"gamma": {"low": "x"}}})
    assert err.cause == f"{WHERE}: space.gamma.low = 'x' is not a number or null"


def test_unknown_keys_name_the_key_and_the_allowed_ones():
    err = error_of({"ranges": {"speed": [0, 1]}})
    assert err.cause == f"{WHERE}: unknown key ranges.'speed'"
    assert err.fix == "allowed keys under ranges: speed_mps, weight"
    err = error_of({"sead": 1}, Needs)
    assert err.cause == f"{WHERE}: unknown key 'sead'" and err.fix == "allowed keys: count, name"
    err = error_of({"space": {"gamma": {"lo": 1}}})  # inside a mapping of sections
    assert err.cause == f"{WHERE}: unknown key space.gamma.'lo'"
    assert err.fix == "allowed keys under space.gamma: high, low"


def test_a_mapping_for_a_union_names_the_bad_key_of_its_section():
    err = error_of({"normalize": {"wieght": 1}})
    assert err.cause == f"{WHERE}: unknown key normalize.'wieght'"
    err = error_of({"normalize": 2})
    assert err.cause == f"{WHERE}: normalize = 2 is not bool or Ranges"
    err = error_of({"rate": True})
    assert err.cause == f"{WHERE}: rate = True is not float or str"


def test_missing_keys_wrong_lengths_and_wrong_shapes():
    err = error_of({"count": 2}, Needs)
    assert err.cause == f"{WHERE}: missing key 'name'" and err.fix == "add it"
    assert build(Needs, {"name": "a"}, WHERE) == Needs(name="a", count=1)
    for box in ([1, 2], [1, 2, 3, 4]):
        err = error_of({"box": box})
        assert err.cause == f"{WHERE}: box = {box!r} is not a list of 3 items or null"
    err = error_of({"sizes": 64})
    assert err.cause == f"{WHERE}: sizes = 64 is not a list (Tuple[int, ...])"
    err = error_of({"ranges": [0, 1]})
    assert err.cause == f"{WHERE}: ranges = [0, 1] is not a mapping of Ranges keys"
    err = error_of({"boxes": {1: [0, 1]}})
    assert err.cause == f"{WHERE}: boxes has the key 1, not a string"


def test_literal_values_list_the_allowed_ones():
    err = error_of({"mode": "gallop"})
    assert err.cause == f"{WHERE}: mode = 'gallop' is not allowed"
    assert err.fix == "choose one of 'walk', 'trot'"


def test_a_section_s_own_check_keeps_its_fix_and_gains_the_file_and_key():
    err = error_of({"ranges": {"weight": -1}})
    assert err.cause == f"{WHERE}: ranges: weight = -1.0 must be >= 0"
    assert err.fix == "give a weight >= 0"
    err = error_of({"maybe": {"speed_mps": [1, 0]}})
    assert err.cause == f"{WHERE}: maybe: speed_mps must be [low, high]"
    assert err.fix == f"change that value in {WHERE} or its --set override"


def test_no_pydantic_error_comes_out(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("ranges:\n  speed_mps: [0.1, fast]\n", encoding="utf-8")
    with pytest.raises(ConfigError) as caught:
        load_config(Top, path)
    assert caught.value.cause == f"{path}: ranges.speed_mps[1] = 'fast' is not a number"
    assert caught.value.__cause__ is None and caught.value.__suppress_context__
    assert "\n" not in str(caught.value)
    cfg = load_config(Top, path, ["ranges.speed_mps=[0.1, 0.2]", "seed=4"])
    assert cfg.ranges.speed_mps == (0.1, 0.2) and cfg.seed == 4
