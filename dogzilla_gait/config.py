"""Configuration files: YAML into frozen, validated values.

A config section is checked against a *schema*: a frozen dataclass, or a callable whose
typed keyword arguments (with defaults) are the allowed keys (the env's ``__init__`` is
its own schema, so its tunables are written down once). Unknown keys and ill-typed values
fail with the key, the file and the allowed values; nothing is ever ``eval``-ed.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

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
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def coerce(value: Any, hint: Any, key: str, where: str) -> Any:
    """Check ``value`` against a type hint, converting YAML lists to tuples and ints to floats.

    Raises:
        ConfigError: the value does not fit; the message names the key and the file.
    """
    if hint is Any:
        return value
    origin = typing.get_origin(hint)
    if origin is Union:
        return _coerce_union(value, hint, key, where)
    if origin is typing.Literal:
        return _coerce_literal(value, hint, key, where)
    if origin in (tuple, Tuple, list, List, Sequence):
        return _coerce_sequence(value, hint, key, where)
    if origin in (dict, Dict, Mapping):
        return _coerce_mapping(value, hint, key, where)
    if dataclasses.is_dataclass(hint):
        return _coerce_dataclass(value, hint, key, where)
    return _coerce_scalar(value, hint, key, where)


def _bad(value: Any, key: str, where: str, expected: str) -> ConfigError:
    """The error for a value that is not what its key expects."""
    return ConfigError(f"{where}: {key} = {value!r} is not {expected}", f"give {key} as {expected}")


def _coerce_union(value: Any, hint: Any, key: str, where: str) -> Any:
    """A Union (or Optional): None when allowed, else the first option the value fits."""
    args = typing.get_args(hint)
    if value is None and type(None) in args:
        return None
    errors = []
    for option in args:
        if option is type(None):
            continue
        try:
            return coerce(value, option, key, where)
        except ConfigError as exc:
            errors.append((option, exc))
    # A mapping given for the one dataclass option: its own error names the bad key.
    sections = [exc for option, exc in errors if dataclasses.is_dataclass(option)]
    if isinstance(value, dict) and len(sections) == 1:
        raise sections[0]
    raise _bad(value, key, where, " or ".join(_type_name(a) for a in args))


def _coerce_literal(value: Any, hint: Any, key: str, where: str) -> Any:
    """A Literal: the value when it is one of the allowed ones."""
    args = typing.get_args(hint)
    if value not in args:
        raise ConfigError(
            f"{where}: {key} = {value!r} is not allowed",
            f"choose one of {', '.join(repr(a) for a in args)}",
        )
    return value


def _coerce_sequence(value: Any, hint: Any, key: str, where: str) -> Any:
    """A tuple, list or Sequence: a YAML list, each item coerced (tuples become tuples)."""
    if not isinstance(value, (list, tuple)):
        raise _bad(value, key, where, f"a list ({_type_name(hint)})")
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (tuple, Tuple) and args and args[-1] is not Ellipsis:
        return _coerce_fixed_tuple(value, args, key, where)
    item = args[0] if args else Any
    items = [coerce(v, item, f"{key}[{i}]", where) for i, v in enumerate(value)]
    return tuple(items) if origin in (tuple, Tuple) else items


def _coerce_fixed_tuple(value: Any, args: Tuple[Any, ...], key: str, where: str) -> Any:
    """A fixed-length tuple: as many items as types, each coerced to its own."""
    if len(args) != len(value):
        raise _bad(value, key, where, f"a list of {len(args)} items")
    return tuple(coerce(v, a, f"{key}[{i}]", where) for i, (v, a) in enumerate(zip(value, args)))


def _coerce_mapping(value: Any, hint: Any, key: str, where: str) -> Any:
    """A dict or Mapping: a YAML mapping (its values coerced when they are dataclasses)."""
    if not isinstance(value, dict):
        raise _bad(value, key, where, "a mapping")
    args = typing.get_args(hint)
    if len(args) == 2 and dataclasses.is_dataclass(args[1]):  # e.g. {name: ParamSpace}
        return {k: coerce(v, args[1], f"{key}.{k}", where) for k, v in value.items()}
    return dict(value)


def _coerce_dataclass(value: Any, hint: Any, key: str, where: str) -> Any:
    """A dataclass: an instance of it, or a mapping built into one (its keys checked)."""
    if isinstance(value, hint):
        return value
    if not isinstance(value, dict):
        raise _bad(value, key, where, f"a mapping of {hint.__name__} keys")
    return build(hint, value, where, prefix=f"{key}.")


def _is_number(value: Any) -> bool:
    """An int or a float, not a bool."""
    return not isinstance(value, bool) and isinstance(value, (int, float))


def _is_integer(value: Any) -> bool:
    """An int, not a bool."""
    return not isinstance(value, bool) and isinstance(value, int)


# The scalar types a config value may have: what the error calls them, and their check.
_SCALARS: Dict[type, Tuple[str, Callable[[Any], bool]]] = {
    float: ("a number", _is_number),
    int: ("an integer", _is_integer),
    bool: ("true or false", lambda value: isinstance(value, bool)),
    str: ("a string", lambda value: isinstance(value, str)),
}


def _coerce_scalar(value: Any, hint: Any, key: str, where: str) -> Any:
    """A number, integer, flag or string (ints become floats where a float is asked)."""
    scalar = _SCALARS.get(hint) if isinstance(hint, type) else None
    if scalar is not None:
        expected, fits = scalar
        if not fits(value):
            raise _bad(value, key, where, expected)
        return float(value) if hint is float else value
    if isinstance(hint, type) and not isinstance(value, hint):
        raise _bad(value, key, where, _type_name(hint))
    return value


def validate(
    schema: Union[type, Callable[..., Any]],
    data: Mapping[str, Any],
    where: str,
    prefix: str = "",
    require_all: bool = False,
) -> Dict[str, Any]:
    """Check a mapping against a schema and return the coerced values (given keys only)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {prefix or 'the config'} must be a mapping", "fix the YAML")
    spec = schema_fields(schema)
    out: Dict[str, Any] = {}
    for key, value in data.items():
        if key not in spec:
            raise ConfigError(
                f"{where}: unknown key {prefix}{key!r}",
                f"allowed keys{' under ' + prefix.rstrip('.') if prefix else ''}: "
                f"{', '.join(sorted(spec))}",
            )
        out[key] = coerce(value, spec[key][0], prefix + str(key), where)
    if require_all:
        missing = [k for k, (_, default) in spec.items() if default is _MISSING and k not in out]
        if missing:
            raise ConfigError(f"{where}: missing key {prefix}{missing[0]!r}", "add it")
    return out


def build(schema: type, data: Mapping[str, Any], where: str, prefix: str = "") -> Any:
    """Validate ``data`` and construct the dataclass ``schema`` from it."""
    values = validate(schema, data, where, prefix, require_all=True)
    section = prefix.rstrip(".") or "config"
    try:
        return schema(**values)
    except DogzillaError as exc:  # a check shared with the CLI: keep its fix, add the file
        raise ConfigError(f"{where}: {section}: {exc.cause}", exc.fix) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{where}: {section}: {exc}", f"change that value in {where} or its --set override"
        ) from None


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
