"""Helpers for frozen config dataclasses: overrides from `key=value` strings."""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Sequence

from mjxnav.errors import ConfigError


def _convert(field: dataclasses.Field, text: str, hints: dict[str, Any]) -> Any:
  typ = hints.get(field.name, field.type)
  origin = typing.get_origin(typ)
  args = typing.get_args(typ)
  if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
    if text.lower() in ('none', 'null'):
      return None
    typ = next(a for a in args if a is not type(None))
    origin = typing.get_origin(typ)
    args = typing.get_args(typ)
  if typ is bool:
    low = text.lower()
    if low in ('1', 'true', 'yes', 'on'):
      return True
    if low in ('0', 'false', 'no', 'off'):
      return False
    raise ValueError(f'expected true/false, got {text!r}')
  if typ in (int, float, str):
    if typ is int:
      try:
        value = float(text)  # accepts 1e6
      except ValueError:
        raise ValueError(f'expected an integer, got {text!r}') from None
      if not math.isfinite(value) or value != int(value):
        raise ValueError(f'expected an integer, got {text!r}')
      return int(value)
    if typ is float:
      try:
        return float(text)
      except ValueError:
        raise ValueError(f'expected a number, got {text!r}') from None
    return typ(text)
  if origin is tuple:
    items = [s for s in text.replace('(', '').replace(')', '').split(',') if s.strip()]
    elem = args[0] if args else str
    return tuple(elem(s.strip()) for s in items)
  if typing.get_origin(typ) is typing.Literal:
    if text not in args:
      raise ValueError(f'expected one of {", ".join(map(str, args))}, got {text!r}')
    return text
  raise ValueError(f'cannot set a field of type {typ} from the command line')


def apply_overrides(cfg, overrides: Sequence[str]):
  """Returns `cfg` with `key=value` overrides applied (types from the dataclass).

  Raises ConfigError naming the valid keys for an unknown key, or the expected type
  for a malformed value.
  """
  if not overrides:
    return cfg
  fields = {f.name: f for f in dataclasses.fields(cfg)}
  hints = typing.get_type_hints(type(cfg))
  changes = {}
  for item in overrides:
    if '=' not in item:
      raise ConfigError(f'override {item!r} is not key=value')
    key, text = item.split('=', 1)
    key = key.strip().replace('-', '_')
    if key not in fields:
      raise ConfigError(
          f'unknown {type(cfg).__name__} key {key!r}; valid keys: {", ".join(sorted(fields))}')
    try:
      changes[key] = _convert(fields[key], text.strip(), hints)
    except (ValueError, TypeError) as e:
      raise ConfigError(f'bad value for {key}: {e}') from None
  return dataclasses.replace(cfg, **changes)


def check_types(cls, values: dict[str, Any], what: str) -> None:
  """Raises ConfigError unless each of `values` fits its field's type in `cls`
  (int, float, bool, str or a Literal of str; tuples and other types are not checked).
  """
  hints = typing.get_type_hints(cls)
  for key, v in values.items():
    typ = hints.get(key)
    origin = typing.get_origin(typ)
    if origin is typing.Literal:
      ok, want = v in typing.get_args(typ), 'one of ' + ', '.join(map(repr, typing.get_args(typ)))
    elif typ is bool:
      ok, want = isinstance(v, bool), 'true or false'
    elif typ is int:
      ok, want = isinstance(v, int) and not isinstance(v, bool), 'an integer'
    elif typ is float:
      ok, want = isinstance(v, (int, float)) and not isinstance(v, bool), 'a number'
    elif typ is str:
      ok, want = isinstance(v, str), 'a string'
    else:
      continue
    if not ok:
      raise ConfigError(f'{what} option {key} must be {want}, got {v!r}')


def build(cls, overrides: dict[str, Any], what: str):
  """`cls(**overrides)` for a config dataclass, with one-line ConfigErrors for unknown
  field names (listing the valid ones) and for values of the wrong type. A tuple field
  takes a list (as JSON gives it back) or a single value (as `--env-set key=5` parses)."""
  fields = {f.name for f in dataclasses.fields(cls)}
  unknown = sorted(set(overrides) - fields)
  if unknown:
    raise ConfigError(f'unknown {what} option(s) {", ".join(unknown)}; '
                      f'valid keys: {", ".join(sorted(fields))}')
  check_types(cls, overrides, what)
  hints = typing.get_type_hints(cls)
  overrides = {k: (tuple(v) if isinstance(v, (list, tuple)) else (v,))
               if typing.get_origin(hints.get(k)) is tuple else v
               for k, v in overrides.items()}
  return cls(**overrides)


def to_dict(cfg) -> dict[str, Any]:
  """A JSON-friendly dict of a config dataclass (tuples become lists)."""
  return dataclasses.asdict(cfg)


def from_dict(cls, data: dict[str, Any]):
  """Rebuilds a config dataclass from `to_dict` output, ignoring unknown keys."""
  hints = typing.get_type_hints(cls)
  kwargs = {}
  for f in dataclasses.fields(cls):
    if f.name in data:
      value = data[f.name]
      if isinstance(value, list):
        value = tuple(value)
      kwargs[f.name] = value
  del hints
  return cls(**kwargs)
