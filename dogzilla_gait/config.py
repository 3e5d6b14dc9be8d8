"""Configuration files: YAML into frozen, validated values.

A config section is checked against a *schema*: a frozen dataclass, or a callable whose
typed keyword arguments (with defaults) are the allowed keys (the env's ``__init__`` is
its own schema, so its tunables are written down once). pydantic checks the values: each
dataclass becomes a TypedDict of its keys that refuses others, scalars are strict (a bool
is no number and a number no string) while YAML lists become tuples where a tuple is asked
and ints floats where a float is. pydantic's first error becomes one ConfigError line
naming the file, the dotted key and what was expected; nothing is ever ``eval``-ed.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import functools
import inspect
import types
import typing
from pathlib import Path
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

from pydantic import (
    ConfigDict,
    Strict,
    StrictBool,
    StrictInt,
    StrictStr,
    TypeAdapter,
    ValidationError,
    WrapValidator,
    with_config,
)
from pydantic_core import PydanticCustomError
from typing_extensions import Annotated, NotRequired, Required, TypedDict

from dogzilla_gait.errors import ConfigError, DogzillaError
from dogzilla_gait.reading import read_text

_MISSING = object()


def schema_fields(schema: Union[type, Callable[..., Any]]) -> Dict[str, Tuple[Any, Any]]:
    """``{key: (type hint, default)}`` of a dataclass or of a callable's keyword arguments."""
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        out = {}
        for f in dataclasses.fields(schema):
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = _MISSING
            out[f.name] = (hints.get(f.name, Any), default)
        return out
    hints = typing.get_type_hints(schema)
    out = {}
    for name, param in inspect.signature(schema).parameters.items():
        if name == "self" or param.kind in (param.VAR_KEYWORD, param.VAR_POSITIONAL):
            continue
        default = _MISSING if param.default is param.empty else param.default
        out[name] = (hints.get(name, Any), default)
    return out


def _type_name(hint: Any) -> str:
    """How an error names a type: ``null``, ``str``, ``Tuple[float, float]``, ``SimOptions``."""
    if hint is type(None):
        return "null"
    return hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")


# The scalar hints pydantic checks strictly (a bool is no number, a number no string, an int
# is a float where a float is asked), and what an error calls them.
_SCALARS: Dict[Any, Tuple[Any, str]] = {
    float: (Annotated[float, Strict()], "a number"),
    int: (StrictInt, "an integer"),
    bool: (StrictBool, "true or false"),
    str: (StrictStr, "a string"),
}
_UNIONS = (Union, getattr(types, "UnionType", Union))
# pydantic's error type of a section the dataclass itself refused (its __post_init__ checks).
_REFUSED = "section_refused"


@functools.lru_cache(maxsize=None)
def _checked(hint: Any) -> Any:
    """The hint as pydantic checks it: strict scalars, each dataclass a :func:`_section`.

    Lists, tuples and mappings stay lax, so a YAML list becomes a tuple where the hint is one.
    """
    if dataclasses.is_dataclass(hint):
        return _section(hint)
    if hint in _SCALARS:
        return _SCALARS[hint][0]
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if not args or origin is typing.Literal:
        return hint
    args = tuple(a if a is Ellipsis else _checked(a) for a in args)
    return Union[args] if origin in _UNIONS else origin[args]


def _section(schema: Any) -> Any:
    """A dataclass for pydantic: a TypedDict of its keys (no others), built into the dataclass."""
    keys = {
        key: (Required if default is _MISSING else NotRequired)[_checked(hint)]
        for key, (hint, default) in schema_fields(schema).items()
    }
    typed = TypedDict(schema.__name__, keys)  # type: ignore[misc]
    config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)
    return Annotated[with_config(config)(typed), WrapValidator(functools.partial(_build, schema))]


def _build(schema: Any, value: Any, check: Any) -> Any:
    """An instance of ``schema`` as it is, else one built from the checked mapping ``value``.

    The dataclass's own refusal (its ``__post_init__``) becomes a pydantic error at its key.
    """
    if isinstance(value, schema):
        return value
    values = check(value)
    try:
        return schema(**values)
    except DogzillaError as exc:  # a check shared with the CLI: keep its fix, add the file
        cause, fix = exc.cause, exc.fix
    except (TypeError, ValueError) as exc:
        cause, fix = str(exc), ""
    raise PydanticCustomError(_REFUSED, "{cause}", {"cause": cause, "fix": fix})


@functools.lru_cache(maxsize=None)
def _adapter(hint: Any) -> TypeAdapter:
    return TypeAdapter(_checked(hint))


def coerce(value: Any, hint: Any, key: str, where: str) -> Any:
    """Check ``value`` against a type hint with pydantic (YAML lists to tuples, ints to floats).

    Dataclasses are built from mappings (unknown keys refused), Optional, Union and Literal
    checked; a bool is never a number nor a number a bool.

    Raises:
        ConfigError: the value does not fit; the message names the key and the file.
    """
    try:
        return _adapter(hint).validate_python(value)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        # An unknown key first: a misspelt key is also a missing one, and its error lists the keys.
        first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
        raise _config_error(first, value, hint, key, where) from None


def _bad(value: Any, key: str, where: str, expected: str) -> ConfigError:
    """The error for a value that is not what its key expects."""
    key = key or "the config"
    return ConfigError(f"{where}: {key} = {value!r} is not {expected}", f"give {key} as {expected}")


def _step(hint: Any, value: Any, key: str, part: Any) -> Tuple[Any, Any, str]:
    """One step of an error location into a sequence or mapping: (hint, value, dotted key)."""
    try:
        value = value[part]
    except (LookupError, TypeError):
        value = _MISSING
    args = typing.get_args(hint)
    if isinstance(part, int):
        fixed = typing.get_origin(hint) is tuple and args and args[-1] is not Ellipsis
        return (args[part] if fixed else args[0]) if args else Any, value, f"{key}[{part}]"
    return args[1] if len(args) == 2 else Any, value, f"{key}.{part}" if key else str(part)


def _config_error(error: Any, value: Any, hint: Any, key: str, where: str) -> ConfigError:
    """The ConfigError of pydantic's first error: its ``loc`` followed through the hint."""
    loc, last = list(error["loc"]), None
    if error["type"] == "missing":  # the location ends in the missing key (or item)
        last = loc.pop()
    elif loc[-1:] == ["[key]"]:  # it ends in a mapping key of the wrong type, then "[key]"
        last = loc[-2]
        del loc[-2:]
    nullable = False  # the hint at the error is an Optional one
    while True:
        if typing.get_origin(hint) in _UNIONS:
            members = [a for a in typing.get_args(hint) if a is not type(None)]
            if len(members) > 1:
                return _union_error(value, hint, key, where)
            hint, nullable = members[0], True
        if not loc:
            break
        part, nullable = loc.pop(0), False
        if dataclasses.is_dataclass(hint):
            fields = schema_fields(hint)
            if part not in fields:
                return _unknown_key(hint, part, key, where)
            key = f"{key}.{part}" if key else part
            value = value.get(part, _MISSING) if isinstance(value, dict) else _MISSING
            hint = fields[part][0]
        else:
            hint, value, key = _step(hint, value, key, part)
    return _final_error(value, hint, key, where, error, last, nullable)


def _final_error(
    value: Any, hint: Any, key: str, where: str, error: Any, last: Any, nullable: bool
) -> ConfigError:
    """The error at the end of the location: ``last`` is a missing key or a bad mapping key."""
    kind = error["type"]
    if kind == "missing" and dataclasses.is_dataclass(hint):
        return ConfigError(f"{where}: missing key {key + '.' if key else ''}{last!r}", "add it")
    if kind == _REFUSED:
        ctx = error["ctx"]
        fix = ctx["fix"] or f"change that value in {where} or its --set override"
        return ConfigError(f"{where}: {key or 'config'}: {ctx['cause']}", fix)
    if error["loc"][-1:] == ("[key]",):
        return ConfigError(f"{where}: {key} has the key {last!r}, not a string", "quote it")
    return _wrong_value(value, hint, key, where, kind, nullable)


def _union_error(value: Any, hint: Any, key: str, where: str) -> ConfigError:
    """A value no option of a Union fits: a mapping given where one option is a mapping (or a
    list where one is a list) reports that option's error, naming the bad item inside it."""
    options = [a for a in typing.get_args(hint) if _yaml_kind(a) == _yaml_kind(type(value))]
    if isinstance(value, (dict, list)) and len(options) == 1:
        try:
            coerce(value, options[0], key, where)
        except ConfigError as exc:
            return exc
    return _bad(value, key, where, " or ".join(_type_name(a) for a in typing.get_args(hint)))


def _yaml_kind(hint: Any) -> str:
    """What a YAML value for ``hint`` is written as: a mapping, a list or a scalar."""
    origin = typing.get_origin(hint) or hint
    if dataclasses.is_dataclass(hint) or origin in (dict, collections.abc.Mapping):
        return "mapping"
    return "list" if origin in (tuple, list, collections.abc.Sequence) else "scalar"


def _unknown_key(schema: Any, name: Any, key: str, where: str) -> ConfigError:
    """A key the section ``schema`` at ``key`` does not have."""
    allowed = ", ".join(sorted(schema_fields(schema)))
    under = f" under {key}" if key else ""
    prefix = f"{key}." if key else ""
    return ConfigError(f"{where}: unknown key {prefix}{name!r}", f"allowed keys{under}: {allowed}")


def _wrong_value(
    value: Any, hint: Any, key: str, where: str, kind: str, nullable: bool
) -> ConfigError:
    """A value of the wrong type (or length) for ``hint``, said the way the config reads."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return ConfigError(
            f"{where}: {key} = {value!r} is not allowed",
            f"choose one of {', '.join(repr(a) for a in args)}",
        )
    if dataclasses.is_dataclass(hint):
        expected = f"a mapping of {hint.__name__} keys"
    elif hint in _SCALARS:
        expected = _SCALARS[hint][1]
    elif origin is tuple and args[-1:] != (Ellipsis,) and kind in ("missing", "too_long"):
        expected = f"a list of {len(args)} items"
    elif _yaml_kind(hint) == "list":
        expected = f"a list ({_type_name(hint)})"
    elif _yaml_kind(hint) == "mapping":
        expected = "a mapping"
    else:
        expected = _type_name(hint)
    return _bad(value, key, where, expected + (" or null" if nullable else ""))


def build(schema: type, data: Mapping[str, Any], where: str) -> Any:
    """Check ``data`` against the dataclass ``schema`` and construct it (frozen).

    Raises:
        ConfigError: an unknown, missing or ill-typed key, or a value the dataclass refuses.
    """
    return coerce(data, schema, "", where)


def load_yaml(path: Union[str, Path]) -> Dict[str, Any]:
    """Read a YAML mapping; a missing, unreadable or malformed file raises ConfigError."""
    import yaml

    p = Path(path)
    text = read_text(p, "config", ConfigError, "check the path (see configs/)")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p} is not valid YAML: {exc}", "fix the file") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping", "fix the file")
    return data


def apply_overrides(data: Dict[str, Any], overrides: Sequence[str]) -> Dict[str, Any]:
    """Apply ``--set key.sub=value`` overrides (values parsed as YAML scalars or lists)."""
    import copy

    import yaml

    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} has no '='", "write --set key=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {part} is not a section", "check the key")
            node = child
        node[parts[-1]] = value
    return out


def load_config(
    schema: type,
    path: Optional[Union[str, Path]],
    overrides: Sequence[str] = (),
    check: Optional[Callable[[Any, str], None]] = None,
) -> Any:
    """Load a YAML file (or nothing) plus ``--set`` overrides into the frozen dataclass ``schema``.

    Args:
        schema: the config's dataclass.
        path: the YAML file (None: defaults and overrides only).
        overrides: ``key.sub=value`` strings (:func:`apply_overrides`).
        check: optional ``(config, where) -> None`` for what the schema cannot say (e.g.
            that the env accepts its arguments); raises ConfigError.

    Raises:
        ConfigError: unreadable file, unknown or ill-typed key (named, with the file).
    """
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides)
    where = str(path) if path is not None else "--set"
    config = build(schema, data, where)
    if check is not None:
        check(config, where)
    return config


def to_plain(value: Any) -> Any:
    """A dataclass tree as plain dicts/lists, for writing the resolved config."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    return value
