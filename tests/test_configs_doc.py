"""docs/configs.md against the code: the keys the loaders accept, their defaults, the YAMLs.

The key sets come from the schemas the loaders check against (the config dataclasses,
and for ``env:`` the env constructors' signatures), never from the doc itself. Nothing
here builds an env or loads a MuJoCo model.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import re
import typing
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pytest
import yaml

from dogzilla_gait.config import _MISSING, coerce, schema_fields
from dogzilla_gait.envs import COMMAND_ENV_ID, ENV_ID, RESIDUAL_ENV_ID, STEER_ENV_ID
from dogzilla_gait.envs.command_env import CommandSettings, DogzillaCommandEnv
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv, GaitSettings
from dogzilla_gait.envs.gait_render import RENDER_QUALITIES
from dogzilla_gait.envs.gait_spaces import ACTION_RANGES
from dogzilla_gait.envs.randomization import DisturbanceRanges, SimOptions
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv, ResidualSettings
from dogzilla_gait.envs.steer_env import DogzillaSteerEnv, SteerSettings
from dogzilla_gait.errors import DogzillaError
from dogzilla_gait.policies import gait_file
from dogzilla_gait.policies.gait import GAITS, PARAM_RANGES, PHASE_ORDERS, SHAPES, GaitParams
from dogzilla_gait.train import config, config_base, steer_search, study_config, tune

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "configs.md"
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
COLUMNS = ["key", "type", "unit", "range / allowed values", "default", "meaning"]
NO_DEFAULT = "—"  # a row the code gives no default (tune.space: not drawn by default)
REQUIRED = "required"

ENV_HEADINGS = {
    ENV_ID: "env (DogzillaGait-v1)",
    RESIDUAL_ENV_ID: "env (DogzillaResidual-v0)",
    STEER_ENV_ID: "env (DogzillaSteer-v0)",
    COMMAND_ENV_ID: "env (DogzillaCommand-v0)",
}
RANGES_HEADING = "search.ranges, pareto.ranges"
SPACE_HEADING = "tune.space"
PARAM_SPACE_HEADING = "tune.space.<name>"
GAIT_FILE_HEADING = "Gait file keys"
TOP_HEADINGS = {
    "train": "Top level (train)",
    "search": "Top level (search)",
    "pareto": "Top level (pareto)",
    "tune": "Top level (tune)",
    "steer": "Top level (steer)",
}

# Tables whose rows are a config dataclass's fields (the loader's schema).
DATACLASS_TABLES: Dict[str, type] = {
    TOP_HEADINGS["train"]: config.TrainConfig,
    ENV_HEADINGS[ENV_ID]: config_base.EnvConfig,
    ENV_HEADINGS[RESIDUAL_ENV_ID]: config_base.ResidualEnvConfig,
    ENV_HEADINGS[COMMAND_ENV_ID]: config_base.CommandEnvConfig,
    "env.randomize_options": SimOptions,
    "env.disturbances": DisturbanceRanges,
    "ppo": config.PPOConfig,
    "ppo.normalize": config.NormalizeConfig,
    "ppo.policy_kwargs": config.PolicyKwargs,
    "eval": config_base.EvalConfig,
    "gait_export": config.GaitExportConfig,
    TOP_HEADINGS["search"]: study_config.SearchConfig,
    "search": study_config.SearchSettings,
    TOP_HEADINGS["pareto"]: study_config.ParetoConfig,
    "pareto": study_config.ParetoSettings,
    TOP_HEADINGS["tune"]: tune.TuneConfig,
    "tune": tune.TuneSettings,
    PARAM_SPACE_HEADING: tune.ParamSpace,
    TOP_HEADINGS["steer"]: steer_search.SteerSearchConfig,
    ENV_HEADINGS[STEER_ENV_ID]: steer_search.SteerEnvConfig,
    "steer": steer_search.SteerSettings,
    "steer.grid": steer_search.SteerGrid,
}
# Tables of named entries inside a mapping (the names the code looks up).
NAMED_TABLES = (RANGES_HEADING, SPACE_HEADING, GAIT_FILE_HEADING)

# String keys whose allowed values are a tuple in the code, not a Literal hint.
CHOICES: Dict[Tuple[str, str], Tuple[str, ...]] = {
    (ENV_HEADINGS[ENV_ID], "gait"): GAITS,
    (ENV_HEADINGS[ENV_ID], "shape"): SHAPES,
    (ENV_HEADINGS[ENV_ID], "phase_order"): PHASE_ORDERS,
    (ENV_HEADINGS[ENV_ID], "render_quality"): RENDER_QUALITIES,
    (ENV_HEADINGS[STEER_ENV_ID], "gait"): GAITS,
    (ENV_HEADINGS[STEER_ENV_ID], "shape"): SHAPES,
    (ENV_HEADINGS[STEER_ENV_ID], "phase_order"): PHASE_ORDERS,
    (ENV_HEADINGS[STEER_ENV_ID], "render_quality"): RENDER_QUALITIES,
    ("pareto", "phase_orders"): PHASE_ORDERS,
    ("pareto", "shapes"): SHAPES,
    (GAIT_FILE_HEADING, "gait"): GAITS,
    (GAIT_FILE_HEADING, "shape"): SHAPES,
    (GAIT_FILE_HEADING, "phase_order"): PHASE_ORDERS,
}

# A key ending in a unit suffix has that unit in its row (longest suffix first).
UNIT_SUFFIXES = (
    ("_rad_s", "rad/s"),
    ("_radps", "rad/s"),
    ("_mps", "m/s"),
    ("_deg", "deg"),
    ("_mm", "mm"),
    ("_kg", "kg"),
    ("_ns", "N·s"),
    ("_s", "s"),
    ("_m", "m"),
)


@dataclasses.dataclass(frozen=True)
class Row:
    key: str
    type: str
    unit: str
    allowed: str
    default: str
    meaning: str


def parse_doc(text: str) -> Dict[str, Dict[str, Row]]:
    """``{heading: {key: row}}`` of every table under a ``###`` heading (backticks dropped)."""
    tables: Dict[str, Dict[str, Row]] = {}
    heading: Optional[str] = None
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("## "):
            heading = None
        elif line.startswith("### "):
            heading = line[4:].replace("`", "").strip()
            assert heading not in tables, f"line {number}: heading {heading!r} twice"
            tables[heading] = {}
        elif heading is not None and line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            assert len(cells) == len(COLUMNS), f"line {number}: {len(cells)} cells, not 6"
            if cells == COLUMNS or set(cells[0]) <= set("-"):
                continue
            match = re.fullmatch(r"`([^`]+)`", cells[0])
            assert match, f"line {number}: the key cell {cells[0]!r} is not one `key`"
            key = match.group(1)
            assert key not in tables[heading], f"line {number}: {key!r} twice under {heading}"
            tables[heading][key] = Row(key, *cells[1:])
    return tables


@pytest.fixture(scope="module")
def doc() -> Dict[str, Dict[str, Row]]:
    return parse_doc(DOC.read_text(encoding="utf-8"))


def backticked(cell: str) -> List[str]:
    return re.findall(r"`([^`]*)`", cell)


# --------------------------------------------------------------------------- the code
def env_signature(cls: type) -> Dict[str, Any]:
    """``{keyword: default}`` of an env's ``__init__`` (what its ``env:`` section takes)."""
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name: p.default for p in params if p.name != "self"}


def required_gait_file_keys() -> set:
    """Keys without which the shipped thesis gait stops loading (found by removing each)."""
    doc = json.loads((ROOT / "configs" / "gaits" / "thesis.json").read_text())
    required = set()
    for key in doc:
        try:
            gait_file.gait_file_from_dict({k: v for k, v in doc.items() if k != key})
        except DogzillaError:
            required.add(key)
    return required


def code_table(heading: str) -> Dict[str, Tuple[Any, Any]]:
    """``{key: (type hint or None, default or REQUIRED or NO_DEFAULT)}`` the code gives."""
    if heading in DATACLASS_TABLES:
        return {
            key: (hint, REQUIRED if default is _MISSING else default)
            for key, (hint, default) in schema_fields(DATACLASS_TABLES[heading]).items()
        }
    if heading == RANGES_HEADING:
        return {name: (Tuple[float, float], ACTION_RANGES[name]) for name in PARAM_RANGES}
    if heading == SPACE_HEADING:
        space = tune.TuneSettings().space
        return {name: (tune.ParamSpace, space.get(name, NO_DEFAULT)) for name in tune.TUNABLE}
    if heading == GAIT_FILE_HEADING:
        gait_defaults = dataclasses.asdict(GaitParams())
        file_defaults = {k: d for k, (_, d) in schema_fields(gait_file.GaitFile).items()}
        file_defaults["kind"] = gait_file.KIND
        required = required_gait_file_keys()
        out: Dict[str, Tuple[Any, Any]] = {}
        for key in sorted(gait_file._TOP_KEYS | set(gait_file.PARAM_KEYS)):
            default = gait_defaults.get(key, file_defaults.get(key, REQUIRED))
            out[key] = (None, REQUIRED if key in required else default)
        return out
    raise AssertionError(f"no code table for {heading!r}")


def is_section(default: Any) -> bool:
    """A default that is a whole section (a dataclass, or a mapping of them)."""
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return True
    return (
        isinstance(default, dict)
        and bool(default)
        and all(dataclasses.is_dataclass(v) for v in default.values())
    )


def same(a: Any, b: Any) -> bool:
    """Equal as config values: lists and tuples alike, bools never equal to numbers."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b


# --------------------------------------------------------------------------- (a) keys
def test_every_table_is_a_schema_and_every_schema_a_table(doc):
    expected = set(DATACLASS_TABLES) | set(NAMED_TABLES)
    assert set(doc) == expected, "tables without a schema here, or schemas without a table"


@pytest.mark.parametrize("heading", sorted(set(DATACLASS_TABLES) | set(NAMED_TABLES)))
def test_table_keys_are_the_loader_keys(doc, heading):
    documented, accepted = set(doc[heading]), set(code_table(heading))
    assert not accepted - documented, f"{heading}: keys missing from the doc"
    assert not documented - accepted, f"{heading}: stale rows (no such key in the code)"


def test_env_tables_are_the_env_signatures():
    """The ``env:`` schemas are ``id`` (the steering search's: none) plus exactly each env's
    keyword arguments, and those are the fields of the env's settings groups."""
    for cls, settings, schema, extra in (
        (DogzillaGaitEnv, GaitSettings, config_base.EnvConfig, {"id"}),
        (DogzillaResidualEnv, ResidualSettings, config_base.ResidualEnvConfig, {"id"}),
        (DogzillaCommandEnv, CommandSettings, config_base.CommandEnvConfig, {"id"}),
        (DogzillaSteerEnv, SteerSettings, steer_search.SteerEnvConfig, set()),
    ):
        signature = env_signature(cls)
        fields = schema_fields(schema)
        assert set(fields) == extra | set(signature)
        assert {k: fields[k][1] for k in signature} == signature
        grouped = settings().keywords()
        assert grouped == signature, f"{cls.__name__}: signature is not its groups"
    assert (
        schema_fields(config.ResidualTrainConfig).keys() == schema_fields(config.TrainConfig).keys()
    )


# --------------------------------------------------------------------------- (c) defaults
@pytest.mark.parametrize("heading", sorted(set(DATACLASS_TABLES) | set(NAMED_TABLES)))
def test_documented_defaults_are_the_code_defaults(doc, heading):
    for key, (hint, default) in code_table(heading).items():
        assert key in doc[heading], f"{heading} {key}: no row"
        cell = doc[heading][key].default
        where = f"{heading} {key}: default {cell!r}"
        if isinstance(default, str) and default in (REQUIRED, NO_DEFAULT):
            assert cell == default, f"{where}, the code has {default!r}"
            continue
        if heading in DATACLASS_TABLES and is_section(default):
            assert cell.startswith("see `"), f"{where}: a section's default is 'see `table`'"
            continue
        values = backticked(cell)
        assert len(values) == 1 and cell == f"`{values[0]}`", f"{where} is not one `value`"
        value = yaml.safe_load(values[0])
        if hint is not None:
            value = coerce(value, hint, key, str(DOC))
        assert same(value, default), f"{where}, the code has {default!r}"


def test_allowed_values_are_the_code_choices(doc):
    """Literal keys, and the str keys the code checks against a tuple, list exactly those."""
    checked = dict(CHOICES)
    for heading in DATACLASS_TABLES:
        for key, (hint, _) in code_table(heading).items():
            if typing.get_origin(hint) is typing.Literal:
                checked[(heading, key)] = typing.get_args(hint)
    for (heading, key), values in checked.items():
        cell = doc[heading][key].allowed
        # as YAML reads them: an unquoted `off` would be false, not "off"
        written = {yaml.safe_load(token) for token in backticked(cell)}
        assert written == set(values), f"{heading} {key}: {cell!r} vs {values}"


def test_search_ranges_bounds_are_the_parameter_limits(doc):
    for name, (lo, hi, _unit) in PARAM_RANGES.items():
        cell = doc[RANGES_HEADING][name].allowed
        assert same(yaml.safe_load(backticked(cell)[0]), [lo, hi]), f"{name}: {cell!r}"


def test_units_match_the_key_names(doc):
    for heading, rows in doc.items():
        for key, row in rows.items():
            for suffix, unit in UNIT_SUFFIXES:
                if key.endswith(suffix):
                    assert row.unit == unit, f"{heading} {key}: unit {row.unit!r}, not {unit}"
                    break


# --------------------------------------------------------------------------- (b) YAMLs
def kind_of(data: Dict[str, Any]) -> str:
    """Which command a config file is for, from its sections."""
    for kind in ("tune", "search", "pareto", "steer"):
        if kind in data:
            return kind
    return "train"


def table_of(kind: str, env_id: str, path: Tuple[str, ...]) -> str:
    """The heading of the table that documents the keys of the mapping at ``path``."""
    if not path:
        return TOP_HEADINGS[kind]
    name = ".".join(path)
    if name == "env":
        return ENV_HEADINGS[env_id]
    if name in ("search.ranges", "pareto.ranges"):
        return RANGES_HEADING
    if path[:2] == ("tune", "space") and len(path) == 3:
        return PARAM_SPACE_HEADING
    return name


def yaml_keys(data: Dict[str, Any], path: Tuple[str, ...] = ()):
    """``(path, key, value)`` of every key in a nested YAML mapping."""
    for key, value in data.items():
        yield path, key, value
        if isinstance(value, dict):
            yield from yaml_keys(value, path + (key,))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_yaml_key_is_documented(doc, path):
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    kind = kind_of(data)
    env_id = (data.get("env") or {}).get("id", STEER_ENV_ID if kind == "steer" else ENV_ID)
    documented = 0
    for parent, key, _value in yaml_keys(data):
        heading = table_of(kind, env_id, parent)
        if heading not in doc:
            # a mapping value with free keys (net_arch {pi, vf}): its parent row says so
            assert table_of(kind, env_id, parent[:-1]) in doc, f"{path.name}: {parent}"
            continue
        assert key in doc[heading], f"{path.name}: {'.'.join(parent + (key,))} not under {heading}"
        documented += 1
    assert documented >= len(data)


def test_the_configs_are_all_checked():
    assert {p.name for p in CONFIGS} >= {"ppo.yaml", "search.yaml", "tune.yaml", "pareto.yaml"}
