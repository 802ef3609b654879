"""Typed configs: fields that declare what they allow, and `key=value` overrides.

A config is a frozen dataclass whose fields are made with `field(default, ...)`, which
declares beside the field what values it allows (a range, choices, items of a tuple).
`validate(cfg)` checks every field once, by its type and that declaration, and raises
a one-line `ConfigError` naming the field, the value and what is allowed; configs call
it from `__post_init__` (`Validated`), so no config object holds a bad value.

`apply_overrides(cfg, ['key=value', ...])` is the command line's edge: it parses
strings into typed values (the CLI's `--set`); inside the library configs are built
as objects (`DQNConfig(num_envs=...)`, `dataclasses.replace`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from typing import Any, Sequence

import numpy as np

from mjxnav.errors import ConfigError

__all__ = ['Check', 'field', 'validate', 'Validated', 'check_of', 'apply_overrides', 'build',
           'to_dict', 'from_dict', 'check_types', 'check_out_file', 'FIGURE_FORMATS']


@dataclasses.dataclass(frozen=True)
class Check:
  """What a config field allows, beside its type (every bound optional).

  ge/gt/le/lt bound a number (and each item of a tuple of numbers); `choices` lists
  allowed values; `min_len`/`max_len` bound a tuple's length; `none`: None is allowed.
  """
  ge: float | None = None
  gt: float | None = None
  le: float | None = None
  lt: float | None = None
  choices: tuple | None = None
  min_len: int | None = None
  max_len: int | None = None
  none: bool = False

  def describe(self) -> str:
    """The allowed values in words, e.g. '>= 1', 'in [0, 1]', 'one of a, b'."""
    if self.choices is not None:
      return 'one of ' + ', '.join(map(str, self.choices))
    lo = (f'[{_num(self.ge)}' if self.ge is not None else
          f'({_num(self.gt)}' if self.gt is not None else None)
    hi = (f'{_num(self.le)}]' if self.le is not None else
          f'{_num(self.lt)})' if self.lt is not None else None)
    if lo and hi:
      return f'in {lo}, {hi}'
    if lo:
      return ('>= ' if lo[0] == '[' else '> ') + lo[1:]
    if hi:
      return ('<= ' if hi[-1] == ']' else '< ') + hi[:-1]
    return 'any value'

  def outside(self) -> list:
    """Values this check refuses (for tests): just past each bound, or not a choice."""
    out = []
    if self.ge is not None:
      out.append(self.ge - 1 if float(self.ge).is_integer() else self.ge - 1e-3)
    if self.gt is not None:
      out.append(self.gt)
    if self.le is not None:
      out.append(self.le + 1 if float(self.le).is_integer() else self.le + 1e-3)
    if self.lt is not None:
      out.append(self.lt)
    if self.choices is not None:
      out.append(_not_a_choice(self.choices))
    return out


def _not_a_choice(choices: tuple):
  if all(isinstance(c, str) for c in choices):
    return 'not-' + '-'.join(map(str, choices))
  return max(c for c in choices if isinstance(c, (int, float))) + 1


def _num(x) -> str:
  return f'{x:g}' if isinstance(x, float) else str(x)


def field(default, *, doc: str = '', **check) -> Any:
  """A dataclass field with `default` and the `Check(**check)` it must pass."""
  meta = {'check': Check(**check), 'doc': doc}
  if isinstance(default, (list, dict, set)):
    raise TypeError('config defaults are immutable (use a tuple)')
  return dataclasses.field(default=default, metadata=meta)


def check_of(cls, name: str) -> Check | None:
  """The `Check` declared for field `name` of config class `cls` (None: undeclared)."""
  for f in dataclasses.fields(cls):
    if f.name == name:
      return f.metadata.get('check')
  raise KeyError(name)


def _strip_optional(typ):
  origin = typing.get_origin(typ)
  if origin is typing.Union or origin is types.UnionType:
    args = [a for a in typing.get_args(typ) if a is not type(None)]
    if len(args) == 1:
      return args[0], True
  return typ, False


def _scalar_problem(typ, v) -> str | None:
  """Why `v` is not of scalar type `typ` (None: it is)."""
  if typing.get_origin(typ) is typing.Literal:
    allowed = typing.get_args(typ)
    return None if v in allowed else 'one of ' + ', '.join(map(str, allowed))
  if typ is bool:
    return None if isinstance(v, bool) else 'true or false'
  if typ is int:
    ok = (isinstance(v, int) and not isinstance(v, bool)) or isinstance(v, np.integer)
    return None if ok else 'an integer'
  if typ is float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
      return 'a number'
    return None if math.isfinite(float(v)) else 'a finite number'
  if typ is str:
    return None if isinstance(v, str) else 'a string'
  return None  # other types: the config checks them itself


def _bound_problem(check: Check, v) -> bool:
  if check.choices is not None:
    return v not in check.choices
  if not isinstance(v, (int, float)) or isinstance(v, bool):
    return False
  return ((check.ge is not None and not v >= check.ge) or
          (check.gt is not None and not v > check.gt) or
          (check.le is not None and not v <= check.le) or
          (check.lt is not None and not v < check.lt))


def validate(cfg) -> None:
  """Checks every field of config `cfg` by its type and declared `Check`.

  Raises:
    ConfigError: one line naming the first bad field, its value and what is allowed.
  """
  cls = type(cfg)
  hints = typing.get_type_hints(cls)
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    check = f.metadata.get('check') or Check()
    typ, optional = _strip_optional(hints.get(f.name, f.type))
    if v is None:
      if optional or check.none:
        continue
      _refuse(cls, f.name, v, 'a value, not None')
    if typing.get_origin(typ) is tuple:
      if not isinstance(v, tuple):
        _refuse(cls, f.name, v, 'a tuple (comma-separated values)')
      args = [a for a in typing.get_args(typ) if a is not Ellipsis]
      if ((check.min_len is not None and len(v) < check.min_len) or
          (check.max_len is not None and len(v) > check.max_len)):
        lo = check.min_len or 0
        want = (f'{lo} to {check.max_len}' if check.max_len is not None and
                lo != check.max_len else
                f'exactly {lo}' if check.max_len is not None else f'at least {lo}')
        _refuse(cls, f.name, v, f'{want} item{"" if want.endswith(" 1") else "s"}',
                verb='have')
      for item in v:
        problem = _scalar_problem(args[0], item) if args else None
        if problem or _bound_problem(check, item):
          items = _PLURAL.get(problem or _KIND.get(args[0] if args else None), 'items')
          bound = '' if check.describe() == 'any value' else f' {check.describe()}'
          _refuse(cls, f.name, v, f'{items}{bound}' if check.choices is None
                  else f'items that are {check.describe()}', verb='hold')
      continue
    problem = _scalar_problem(typ, v)
    if problem:
      _refuse(cls, f.name, v, problem + ('' if check.describe() == 'any value'
                                         or problem.startswith('one of')
                                         else f' {check.describe()}'))
    if _bound_problem(check, v):
      what = 'a number' if typ is float else 'an integer' if typ is int else 'a value'
      _refuse(cls, f.name, v, check.describe() if check.choices is not None
              else f'{what} {check.describe()}')


_KIND = {int: 'an integer', float: 'a finite number', str: 'a string', bool: 'true or false'}
_PLURAL = {'an integer': 'integers', 'a finite number': 'finite numbers', 'a number': 'numbers',
           'a string': 'strings', 'true or false': 'booleans'}


def _refuse(cls, name, v, want, verb='be'):
  raise ConfigError(f'{cls.__name__}.{name} must {verb} {want}, got {v!r}')


class Validated:
  """Mixin for frozen config dataclasses: `validate` on construction, then the
  cross-field rules of `_check()` (override it; raise ConfigError)."""

  def __post_init__(self):
    validate(self)
    self._check()

  def _check(self) -> None:
    pass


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


# ---------------------------------------------------------------- output files

FIGURE_FORMATS = ('png', 'pdf', 'svg', 'jpg', 'jpeg')


def check_out_file(path: str, formats: Sequence[str]) -> str:
  """`path` (a file to write) when its extension names one of `formats` and it is not
  a directory; else a one-line ConfigError. Checked before any work, as the format
  comes from the extension."""
  ext = os.path.splitext(str(path))[1].lower().lstrip('.')
  if ext not in formats:
    raise ConfigError(f'{str(path)!r} is not a {"/".join(formats)} file (the format comes '
                      'from the extension)')
  if os.path.isdir(path):
    raise ConfigError(f'{str(path)!r} is a directory; give a file name')
  return str(path)
