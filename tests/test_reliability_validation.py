"""Every value is validated at the edge, by its meaning, once: every field of every
config class and every numeric flag of every command, each tried with NaN and with a
value just outside what it declares, ends in one line naming the field or flag.

A numeric field without a declared range (`config.field(..., ge=...)`), a string
field with neither a Literal type nor choices, or a flag without a checking type
fails these tests unless it is listed below with the reason it takes any value.
"""

import argparse
import dataclasses
import math
import re
import types
import typing

import pytest

from mjxnav import cli
from mjxnav import config as config_lib
from mjxnav.app import presets, runs
from mjxnav.dqn import DQNConfig
from mjxnav.envs import dynamic, hexapod, probe, turtlebot
from mjxnav.errors import ConfigError
from mjxnav.hier import MetaSpec

SPEC = MetaSpec('probe-obs-action', low=('runs/pi1', 'runs/pi2'))
# One valid instance of every config class: the fields are varied from it.
CONFIGS = [
    DQNConfig(),
    turtlebot.TurtlebotConfig(),
    dynamic.DynamicConfig(),
    hexapod.HexapodConfig(),
    probe.DiscountConfig(), probe.PixelCorridorConfig(), probe.SpringConfig(),
    SPEC,
    runs.LowRun('probe-obs-action', 'runs/x'),
    runs.MetaRun(SPEC, 'runs/x'),
    runs.TableRun('probe-obs-action', 'runs/x', low=('runs/pi1',)),
    presets.PRESETS['tiny'],
]
# Fields that take any value of their type, and why.
ANY_VALUE = {
    ('SpringConfig', 'push'): 'a force (N), either way',
    ('TurtlebotConfig', 'course'): 'a key of arena.COURSES, checked in _check (courses can be added)',
    ('DynamicConfig', 'course'): 'as TurtlebotConfig.course',
    ('MetaSpec', 'env'): 'a registered env name, checked when the env is made',
    ('LowRun', 'env'): 'as MetaSpec.env', ('TableRun', 'env'): 'as MetaSpec.env',
    ('LowRun', 'out'): 'a directory path', ('MetaRun', 'out'): 'a directory path',
    ('TableRun', 'out'): 'a directory path',
    ('TableRun', 'meta'): 'a run directory, checked when read',
    ('TableRun', 'single'): 'a run directory, checked when read',
    ('TableRun', 'video_name'): 'a file name under out; its format comes from the extension',
    ('MetaSpec', 'low'): 'gait names or run directories, checked when loaded',
    ('MetaSpec', 'names'): 'labels', ('TableRun', 'low'): 'as MetaSpec.low',
    ('TableRun', 'policies'): 'row names, checked against the table\'s rows',
    ('Preset', 'name'): 'a label', ('Preset', 'elementary_envs'): 'registered env names',
    **{('Preset', k): 'a registered env name' for k in ('pi1_env', 'pi2_env', 'compound_env')},
}


def _all_config_classes():
  """Every `Validated` config class of the package (subclasses included)."""
  out, todo = set(), list(config_lib.Validated.__subclasses__())
  while todo:
    cls = todo.pop()
    if cls.__module__.startswith('mjxnav.'):
      out.add(cls)
    todo += cls.__subclasses__()
  return out


def test_every_config_class_is_enumerated():
  assert _all_config_classes() == {type(c) for c in CONFIGS}


def _kind(typ):
  """('number' | 'string' | 'bool' | None, is a tuple, item type) of a field's type
  (None: a nested config, a mapping or a tuple of tuples: not a value of its own)."""
  args = [a for a in typing.get_args(typ) if a is not type(None)]
  if typing.get_origin(typ) in (typing.Union, types.UnionType) and len(args) == 1:
    typ = args[0]
  if typing.get_origin(typ) is tuple:
    item = next((a for a in typing.get_args(typ) if a is not Ellipsis), str)
    kind, nested, _ = _kind(item)
    return (None, True, item) if nested else (kind, True, item)
  if typ in (int, float):
    return 'number', False, typ
  if typ is str or typing.get_origin(typ) is typing.Literal:
    return 'string', False, typ
  if typ is bool:
    return 'bool', False, typ
  return None, False, typ


def _fields():
  for base in CONFIGS:
    cls = type(base)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
      kind, is_tuple, item = _kind(hints[f.name])
      if kind is not None:
        yield pytest.param(base, f, kind, is_tuple, item, id=f'{cls.__name__}.{f.name}')


FIELDS = list(_fields())


def _refused(base, name, value):
  """The one-line ConfigError of `base` with `name` set to `value`."""
  with pytest.raises(ConfigError) as e:
    dataclasses.replace(base, **{name: value})
  msg = str(e.value)
  assert '\n' not in msg and len(msg) < 300, msg
  return msg


@pytest.mark.parametrize('base,f,kind,is_tuple,item', FIELDS)
def test_every_field_declares_what_it_allows_and_refuses_the_rest(base, f, kind, is_tuple,
                                                                  item):
  cls = type(base).__name__
  check = f.metadata.get('check') or config_lib.Check()
  declared = any(getattr(check, b) is not None for b in ('ge', 'gt', 'le', 'lt', 'choices'))
  declared = declared or typing.get_origin(item) is typing.Literal or kind == 'bool'
  if (cls, f.name) in ANY_VALUE:
    assert not declared, f'{cls}.{f.name} declares a range now: drop it from ANY_VALUE'
  else:
    assert declared, (f'{cls}.{f.name} declares no range: give it one with config.field '
                      '(or list it in ANY_VALUE with the reason it takes any value)')
  n = max(check.min_len or 1, 1)
  wrap = (lambda v: (v,) * n) if is_tuple else (lambda v: v)
  names = re.escape(f'{cls}.{f.name}')
  bad = [float('nan')] if kind == 'number' else []
  bad += check.outside()
  if typing.get_origin(item) is typing.Literal:
    bad.append('not-' + '-'.join(typing.get_args(item)))
  if kind == 'bool':
    bad.append('yes')
  if kind == 'string' and not bad:
    bad.append(1.5)  # not a string
  if is_tuple and check.min_len:
    bad.append(())  # too few items: the value itself, not wrapped
  assert bad or (cls, f.name) in ANY_VALUE
  for v in bad:
    value = v if v == () else wrap(v)
    msg = _refused(base, f.name, value)
    assert re.match(rf'{names} must ', msg), msg
    shown = 'nan' if isinstance(v, float) and math.isnan(v) else repr(value)
    assert msg.endswith(f'got {shown}') or shown in msg, msg


# ------------------------------------------------------------------ the CLI's flags

def _subcommands():
  parser = cli.build_parser()
  sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
  return sub.choices


# Flags (and positionals) whose value is free text, checked where it is used.
TEXT = {'env', 'low', 'policy', 'meta', 'single', 'labels', 'metrics', 'sections', 'mjcf',
        'runs', 'policies', 'check'}
KEY_VALUE = {'set', 'env_set', 'eval_env_set', 'meta_set', 'variant'}  # KEY=VALUE: checked by the config classes


def _flags():
  for cmd, sp in _subcommands().items():
    for a in sp._actions:
      if isinstance(a, (argparse._HelpAction, argparse._StoreTrueAction,
                        argparse._StoreFalseAction)):
        continue
      yield cmd, a


FLAGS = list(_flags())
NUMERIC = [pytest.param(cmd, a.option_strings[0], a.type.check, id=f'{cmd} {a.option_strings[0]}')
           for cmd, a in FLAGS if getattr(a.type, 'check', None) is not None]


def test_every_flag_has_a_checking_type():
  for cmd, a in FLAGS:
    name = a.option_strings[0] if a.option_strings else a.dest
    if a.choices is not None or a.dest in KEY_VALUE or a.dest in TEXT:
      assert a.type is None or a.choices is not None, (cmd, name)
      continue
    assert a.type is not None, (f'{cmd} {name} takes any text: give it an argparse type '
                                '(cli.integer, cli.number, cli.out_file, cli.out_dir)')
    if isinstance(a.default, (int, float)) and not isinstance(a.default, bool):
      assert getattr(a.type, 'check', None) is not None, (cmd, name)
  assert len(NUMERIC) >= 20  # every count, seed, N, time limit of every command


@pytest.mark.parametrize('cmd,flag,check', NUMERIC)
def test_every_numeric_flag_refuses_nan_and_out_of_range(cmd, flag, check, capfd):
  values = ['nan'] + [str(int(v)) if float(v).is_integer() else str(v) for v in check.outside()]
  assert len(values) >= 2
  for text in values:
    assert cli.main([cmd, flag, text]) == 2
    out, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and not out, err
    assert lines[0].startswith(f'mjxnav {cmd}: error: argument {flag}'), lines[0]
    assert repr(text) in lines[0], lines[0]


def test_eval_table_flags_reach_the_table_run(monkeypatch, tmp_path):
  """`eval-table --layout-batch G --sweep-episodes E --course-seeds ...` builds the
  TableRun the sweep plays (G layouts a batch), not the defaults."""
  from mjxnav import app
  got = []
  monkeypatch.setattr(app, 'eval_table', lambda run: got.append(run) or {'files': []})
  assert cli.main(['eval-table', '--env', 'turtlebot-compound', '--low', 'a', 'b',
                   '--course-seeds', '3', '4', '--sweep-episodes', '64', '--layout-batch', '2',
                   '--out', str(tmp_path / 't')]) == 0
  (run,) = got
  assert (run.layout_batch, run.sweep_episodes, run.course_seeds) == (2, 64, (3, 4))
