"""A run's checkpoints (orbax): save, restore, load a policy, and damage handled.

    OUT/checkpoints/last/STEP/   the last `keep_checkpoints` saves (STEP = env steps):
                                 meta (JSON), params, state (the learner; with
                                 `save_replay` also the envs and the replay buffer)
    OUT/checkpoints/best/STEP/   the best evaluation so far: meta and params

orbax writes each save to a temporary directory renamed on completion, so a crash
mid-save leaves nothing that lists as a step. A step whose files were damaged later
(cut short, missing, foreign) is skipped: `RunCheckpoints.restore` falls back to the
newest step that restores and says which step it skipped and why (`damage`, a few
words naming the file); `load_policy` likewise. When no step reads, the error is one
short line: the run directory, the steps and what to do.

orbax refuses zero-size arrays, and every MJX env state holds some (`act`,
`mocap_pos`, ... of a model without actuators or mocap bodies): they are saved as a
one-element stand-in and restored as zeros of their shape (they hold no data).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from mjxnav import config as config_lib
from mjxnav import distributed
from mjxnav.dqn.config import DQNConfig
from mjxnav.dqn.network import make_network
from mjxnav.envs.base import observation_spec
from mjxnav.errors import CheckpointError, ConfigError

FORMAT_VERSION = 1


def jsonable(x):
  """`x` (nested dicts, lists, arrays, numbers) as JSON values; non-finite -> None."""
  if isinstance(x, dict):
    return {k: jsonable(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [jsonable(v) for v in x]
  a = np.asarray(x)
  if a.ndim == 0:
    v = a.item()
    if isinstance(v, float) and not math.isfinite(v):
      return None
    return v
  return [jsonable(v) for v in a]


def manager(path: Path, keep: int | None, read_only: bool = False) -> ocp.CheckpointManager:
  """An orbax manager of one directory of steps (synchronous saves)."""
  # orbax warns that a read-only manager will not save (as asked), and logs a damaged
  # step's _CHECKPOINT_METADATA with its content: `_reading` keeps both quiet.
  with _reading():
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=not read_only, enable_async_checkpointing=False,
        read_only=read_only, cleanup_tmp_directories=not read_only)
    return ocp.CheckpointManager(path.absolute(), options=options)


def read_meta(mngr: ocp.CheckpointManager, step: int) -> dict:
  """The meta (JSON) of `step`; raises what orbax raises when it is damaged."""
  with _reading():
    return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))['meta']


def latest_meta(path: Path) -> dict | None:
  """The meta of the newest step of `path` whose meta reads (None: no such step)."""
  if not path.is_dir():
    return None
  mngr = manager(path, None, read_only=True)
  for step in sorted(mngr.all_steps(), reverse=True):
    try:
      return read_meta(mngr, step)
    except Exception:  # noqa: BLE001 - damaged: an older step may read
      continue
  return None


# ---------------------------------------------------------------- damaged steps

_ABS_PATH = re.compile(r'/[^\s"\'\[\],\\]+')
_DIGEST = re.compile(r'([0-9a-f]{8})[0-9a-f]{8,}')


def _shorten(m: re.Match) -> str:
  return m.group(1) + '...'  # a data file's digest name: its first 8 hex digits


def damage(e: BaseException, step_dir: Path, item: str) -> str:
  """What is wrong with checkpoint `step_dir`, in a few words naming the file, from
  what orbax or tensorstore raised while reading its `item` (meta, params, state):
  their messages hold whole storage specs, thousands of characters."""
  text = str(e)
  low = text.lower()
  root = str(step_dir.absolute()) + '/'
  files = [p.rstrip('.:') for p in _ABS_PATH.findall(text)]
  files = [p for p in files if p.startswith(root) and not (p.endswith('/') or Path(p).is_dir())]
  if 'byte range' in low and 'not valid for value of size' in low:
    what = 'cut short'
  elif (isinstance(e, (FileNotFoundError, KeyError)) or text.startswith('NOT_FOUND')
        or 'does not exist' in low or 'not found' in low):
    what = 'missing'
  else:
    what = 'corrupt or foreign'
  if files:  # the last one named is the innermost (the data file under the item)
    return f'{_DIGEST.sub(_shorten, files[-1][len(root):])} is {what}'
  return f'{item}/ is {what}' if what == 'missing' and isinstance(e, KeyError) else \
      f'a file of {item}/ is {what}'


def summarize(damaged, most: int = 3) -> str:
  """`damaged` notes joined by '; ', the first `most` of them (one short line)."""
  more = len(damaged) - most
  return '; '.join(damaged[:most]) + (f'; {more} more' if more > 0 else '')


@contextlib.contextmanager
def _reading():
  """Around orbax reads of a step that may be damaged: orbax logs what it could not
  parse (a damaged _CHECKPOINT_METADATA, with the file's content) at ERROR level,
  and the caller reports the damage itself, in one line. A failed read also leaves
  echoes behind (`_silence_echoes`), some before its error reaches this frame: the
  filters go in before the read."""
  log = logging.getLogger('absl')
  level = log.level
  log.setLevel(logging.CRITICAL)
  _silence_echoes()
  try:
    yield
  finally:
    log.setLevel(level)


def _silence_echoes() -> None:
  """Keeps the echoes of a failed orbax restore off stderr, from then on.

  orbax closes its event loop on a restore's first error while tensorstore's other
  reads of that restore are still in flight. When they finish they call into the
  closed loop, and Python prints `RuntimeError: Event loop is closed` as an
  unraisable exception (with a traceback), maybe long after (at exit); coroutines of
  orbax's closed unfinished are unraisable too, and their tasks, collected with their
  errors never retrieved, are logged by asyncio with the whole storage spec, and
  those never started warn when collected. All are about a step already reported as
  damaged; any other unraisable exception, warning or asyncio record passes.
  (Installed again before each read, should another hook have replaced it: pytest
  does between tests.)
  """
  if not getattr(sys.unraisablehook, 'mjxnav_echo_filter', False):
    sys.unraisablehook = _echo_filter(sys.unraisablehook)
  # A late callback may print its error through sys.excepthook instead (PyErr_Print).
  if not getattr(sys.excepthook, 'mjxnav_echo_filter', False):
    sys.excepthook = _excepthook_filter(sys.excepthook)
  log = logging.getLogger('asyncio')
  if _not_a_read_echo not in log.filters:
    log.addFilter(_not_a_read_echo)
  # ... and orbax's coroutines that the closed loop never ran warn when collected.
  warnings.filterwarnings('ignore', message=_UNAWAITED_ORBAX, category=RuntimeWarning)


# The coroutines of orbax's metadata store left unawaited by a closed loop.
_UNAWAITED_ORBAX = r"coroutine '\w*(Store|Metadata\w*)\.\w+' was never awaited"


def _echo_filter(previous):
  def hook(unraisable):
    # (a coroutine closed unfinished names itself in `object`)
    if not _is_read_echo(unraisable.exc_value, unraisable.exc_traceback,
                         [getattr(unraisable.object, 'cr_code', None)]):
      previous(unraisable)
  hook.mjxnav_echo_filter = True
  return hook


def _is_read_echo(e, tb, extra_codes=()) -> bool:
  codes = list(extra_codes)
  while tb is not None:
    codes.append(tb.tb_frame.f_code)
    tb = tb.tb_next
  names = {c.co_name for c in codes if c is not None}
  files = [c.co_filename for c in codes if c is not None]
  closed_loop = (isinstance(e, RuntimeError) and str(e) == 'Event loop is closed'
                 and 'call_soon_threadsafe' in names)
  return closed_loop or any(f'orbax{os.sep}checkpoint' in f for f in files)


def _excepthook_filter(previous):
  def hook(kind, value, tb):
    if not _is_read_echo(value, tb):
      previous(kind, value, tb)
  hook.mjxnav_echo_filter = True
  return hook


def _not_a_read_echo(record: logging.LogRecord) -> bool:
  e = record.exc_info[1] if record.exc_info else None
  echo = ('exception was never retrieved' in record.getMessage() and e is not None
          and ('tensorstore' in str(e).lower() or re.match(r'[A-Z_]+: ', str(e))))
  return not echo


# ---------------------------------------------------------------- zero-size leaves

def _stand_ins(tree):
  """`tree` with each zero-size array replaced by a one-element array (orbax refuses
  zero-size arrays)."""
  return jax.tree.map(lambda x: np.zeros((1,), x.dtype) if x.size == 0 else x, tree)


def _restore_target(abstract):
  """Restore targets for a tree saved through `_stand_ins`: zero-size leaves come back
  as their one-element stand-ins, replicated."""
  rep = distributed.replicated()
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct((1,), x.dtype, sharding=rep)
                      if math.prod(x.shape) == 0 else x, abstract)


def _rebuild(restored, abstract):
  """`restored` with the stand-ins turned back into zeros of their leaf's shape."""
  def back(r, a):
    if math.prod(a.shape) == 0:
      return jax.device_put(jnp.zeros(a.shape, a.dtype), a.sharding)
    return r
  return jax.tree.map(back, restored, abstract)


def abstract_of(tree):
  """Restore targets: the shapes, dtypes and shardings of `tree`'s arrays."""
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), tree)


def _replicated(tree):
  dev = distributed.replicated()
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=dev), tree)


# ---------------------------------------------------------------- a run's checkpoints

class Restored(NamedTuple):
  """What `RunCheckpoints.restore` found: the step it restored, that step's meta and
  state dict, and the newer steps it skipped as damaged ('last/STEP: why', newest
  first)."""
  step: int
  meta: dict
  state: dict
  skipped: tuple[str, ...] = ()


class RunCheckpoints:
  """The `last` and `best` checkpoints of one run directory."""

  def __init__(self, out_dir: str | os.PathLike, keep: int):
    self.out = Path(out_dir)
    self.last_dir = self.out / 'checkpoints' / 'last'
    self.best_dir = self.out / 'checkpoints' / 'best'
    self.last = manager(self.last_dir, keep)
    self.best = manager(self.best_dir, 1)
    self._damaged: set[int] = set()  # `last` steps `restore` skipped: saved over

  def close(self) -> None:
    self.last.close()
    self.best.close()

  def save_last(self, step: int, meta: dict, params, state: dict) -> None:
    """Saves `state` (a dict of TrainState fields) and `params` as step `step` (in
    place of a damaged step of that number that `restore` skipped)."""
    if step in self._damaged:
      self.last.delete(step)
      self._damaged.discard(step)
    elif self.last.latest_step() == step:
      return
    self.last.save(step, args=ocp.args.Composite(
        meta=ocp.args.JsonSave(jsonable(meta)), params=ocp.args.StandardSave(params),
        state=ocp.args.StandardSave(_stand_ins(state))), force=True)
    self.last.wait_until_finished()

  def save_best(self, step: int, meta: dict, params) -> None:
    if step in self.best.all_steps():  # left by a run that crashed
      self.best.delete(step)
    self.best.save(step, args=ocp.args.Composite(
        meta=ocp.args.JsonSave(jsonable(meta)), params=ocp.args.StandardSave(params)),
        force=True)
    self.best.wait_until_finished()

  def latest_best(self) -> dict | None:
    """The `best` record of the newest readable best checkpoint, or None."""
    for step in sorted(self.best.all_steps(), reverse=True):
      try:
        return read_meta(self.best, step).get('best')
      except Exception:  # noqa: BLE001 - unreadable: the next best replaces it
        continue
    return None

  def restore(self, abstract_state: Callable[[dict], dict]) -> Restored | None:
    """The newest `last` step that restores whole, or None when there is no step.

    `abstract_state(meta)` gives the restore targets (ShapeDtypeStructs with shardings)
    of the fields that step holds. Damaged newer steps are skipped (`Restored.skipped`
    says which and why) and saved over when the run gets back to them.

    Raises:
      CheckpointError: steps exist but none restores (one line: the run, the steps
        and why, what to do).
    """
    steps = sorted(self.last.all_steps(), reverse=True)
    if not steps:
      return None
    damaged = []
    for step in steps:
      item = 'meta'
      try:
        meta = read_meta(self.last, step)
        abstract = abstract_state(meta)
        item = 'state'
        with _reading():
          restored = self.last.restore(step, args=ocp.args.Composite(
              state=ocp.args.StandardRestore(_restore_target(abstract))))['state']
      except (CheckpointError, ConfigError):
        raise
      except Exception as e:  # noqa: BLE001 - orbax/tensorstore/json: a damaged step
        damaged.append(f'last/{step}: {damage(e, self.last_dir / str(step), item)}')
        self._damaged.add(step)
        continue
      return Restored(step, meta, _rebuild(restored, abstract), tuple(damaged))
    raise CheckpointError(
        f'{self.out}: no checkpoint restores ({summarize(damaged)}); restore the run '
        'directory from a copy, or train into a new --out')


# ---------------------------------------------------------------- policies

def _manager_dirs(path: Path) -> list[Path]:
  cands = [path / 'checkpoints' / 'best', path / 'checkpoints' / 'last', path / 'best',
           path / 'last', path]
  return [p for p in cands if p.is_dir()]


def _read_params(mngr, step: int, meta: dict):
  cfg = config_lib.from_dict(DQNConfig, meta['config'])
  net = make_network(cfg, meta['num_actions'], len(meta['obs_shape']))
  dummy = jnp.zeros((1, *meta['obs_shape']), meta['obs_dtype'])
  abstract = jax.eval_shape(net.init, jax.random.PRNGKey(0), dummy)
  if cfg.num_seeds > 1:
    abstract = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct((cfg.num_seeds,) + x.shape, x.dtype), abstract)
  params = mngr.restore(step, args=ocp.args.Composite(
      params=ocp.args.StandardRestore(_replicated(abstract))))['params']
  return cfg, params


def load_policy(path: str | os.PathLike, which: str = 'best') -> tuple[Any, dict]:
  """Loads the greedy policy's params from a run directory.

  Args:
    path: a run's out_dir, or its `checkpoints/best` or `checkpoints/last` directory.
    which: 'best' (by eval success; falls back to 'last') or 'last'.
  Returns:
    (params of ONE agent (the best seed when num_seeds > 1), meta dict: env_name,
    obs_shape, obs_dtype, num_actions, episode_length, config (dict), env_steps,
    best, eval, `seed_index` and `checkpoint` (the step directory read)).
  Raises:
    CheckpointError: `path` is missing, or holds no checkpoint that reads (one line
      naming the damaged steps).
  """
  if which not in ('best', 'last'):
    raise ConfigError(f"which must be 'best' or 'last', got {which!r}")
  path = Path(path)
  if not path.exists():
    raise CheckpointError(f'no checkpoint directory {path}')
  dirs = _manager_dirs(path)
  if which == 'last':
    dirs = [d for d in dirs if d.name != 'best']
  damaged = []
  for d in dirs:
    try:
      mngr = manager(d, None, read_only=True)
      with _reading():
        steps = sorted(mngr.all_steps(), reverse=True)
    except Exception:  # noqa: BLE001 - not a checkpoint directory
      continue
    for step in steps:
      item = 'meta'
      try:
        meta = read_meta(mngr, step)
        item = 'params'
        with _reading():
          cfg, params = _read_params(mngr, step, meta)
      except Exception as e:  # noqa: BLE001 - orbax/json/shape errors: damaged
        damaged.append(f'{d.name}/{step}: {damage(e, d / str(step), item)}')
        continue
      seed = int((meta.get('best') or {}).get('seed', 0) or 0)
      if cfg.num_seeds > 1:
        params = jax.tree.map(lambda x: x[seed], params)
      return params, dict(meta, seed_index=seed, checkpoint=str(d / str(step)))
  if damaged:
    raise CheckpointError(f'{path}: no checkpoint reads ({summarize(damaged)}); restore the '
                          'run directory from a copy, or train the policy again')
  raise CheckpointError(f'{path} holds no finished checkpoint (expected a run directory '
                        'with checkpoints/best or checkpoints/last)')


def check_compatible(meta: dict, env) -> None:
  """Raises CheckpointError unless `env` has the obs shape/dtype and num_actions of
  the checkpoint `meta`."""
  obs = observation_spec(env)
  have = (tuple(obs.shape), str(np.dtype(obs.dtype)),
          int(getattr(env, 'num_actions', -1)))
  want = (tuple(meta['obs_shape']), str(meta['obs_dtype']), int(meta['num_actions']))
  if have != want:
    raise CheckpointError(
        f'the policy was trained on {meta.get("env_name")!r} with obs {want[0]} '
        f'{want[1]} and {want[2]} actions; this env has obs {have[0]} {have[1]} and '
        f'{have[2]} actions')
