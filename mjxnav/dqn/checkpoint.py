"""A run's checkpoints (orbax): save, restore, load a policy, and damage handled.

    OUT/checkpoints/last/STEP/   the last `keep_checkpoints` saves (STEP = env steps):
                                 meta (JSON), params, state (the learner; with
                                 `save_replay` also the envs and the replay buffer)
    OUT/checkpoints/best/STEP/   the best evaluation so far: meta and params

orbax writes each save to a temporary directory renamed on completion, so a crash
mid-save leaves nothing that lists as a step. A step whose files were damaged later
(truncated, missing, foreign) is skipped: `RunCheckpoints.restore` falls back to the
newest step that reads, and says so; `load_policy` likewise.

orbax refuses zero-size arrays, and every MJX env state holds some (`act`,
`mocap_pos`, ... of a model without actuators or mocap bodies): they are saved as a
one-element stand-in and restored as zeros of their shape (they hold no data).
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from mjxnav import config as config_lib
from mjxnav import distributed
from mjxnav.dqn.config import DQNConfig
from mjxnav.dqn.network import make_network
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
  log = logging.getLogger('absl')
  level = log.level
  if read_only:  # orbax warns that a read-only manager will not save: as asked.
    log.setLevel(logging.ERROR)
  try:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=not read_only, enable_async_checkpointing=False,
        read_only=read_only, cleanup_tmp_directories=not read_only)
    return ocp.CheckpointManager(path.absolute(), options=options)
  finally:
    log.setLevel(level)


def read_meta(mngr: ocp.CheckpointManager, step: int) -> dict:
  """The meta (JSON) of `step`; raises what orbax raises when it is damaged."""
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

class RunCheckpoints:
  """The `last` and `best` checkpoints of one run directory."""

  def __init__(self, out_dir: str | os.PathLike, keep: int):
    self.out = Path(out_dir)
    self.last_dir = self.out / 'checkpoints' / 'last'
    self.best_dir = self.out / 'checkpoints' / 'best'
    self.last = manager(self.last_dir, keep)
    self.best = manager(self.best_dir, 1)

  def close(self) -> None:
    self.last.close()
    self.best.close()

  def save_last(self, step: int, meta: dict, params, state: dict) -> None:
    """Saves `state` (a dict of TrainState fields) and `params` as step `step`."""
    if self.last.latest_step() == step:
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

  def restore(self, abstract_state: Callable[[dict], dict],
              log: Callable[[str], None] | None = None) -> tuple[int, dict, dict] | None:
    """The newest `last` step that restores whole: (step, meta, state dict), or None
    when there is no step at all.

    `abstract_state(meta)` gives the restore targets (ShapeDtypeStructs with shardings)
    of the fields that step holds. A damaged step is skipped with a note to `log`.

    Raises:
      CheckpointError: steps exist but none restores (one line: the run, the steps,
        what to do).
    """
    steps = sorted(self.last.all_steps(), reverse=True)
    if not steps:
      return None
    damaged = []
    for step in steps:
      try:
        meta = read_meta(self.last, step)
        abstract = abstract_state(meta)
        restored = self.last.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(_restore_target(abstract))))['state']
      except (CheckpointError, ConfigError):
        raise
      except Exception as e:  # noqa: BLE001 - orbax/tensorstore/json: a damaged step
        damaged.append(f'{step} ({type(e).__name__})')
        if log:
          log(f'{self.last_dir / str(step)} is damaged ({type(e).__name__}); trying an '
              'older step')
        continue
      return step, meta, _rebuild(restored, abstract)
    raise CheckpointError(
        f'{self.out}: no checkpoint in {self.last_dir} restores (damaged steps: '
        f'{", ".join(damaged)}); delete them, or start a new out_dir')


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
      steps = sorted(mngr.all_steps(), reverse=True)
    except Exception:  # noqa: BLE001 - not a checkpoint directory
      continue
    for step in steps:
      try:
        meta = read_meta(mngr, step)
        cfg, params = _read_params(mngr, step, meta)
      except Exception as e:  # noqa: BLE001 - orbax/json/shape errors: damaged
        damaged.append(f'{d / str(step)} ({type(e).__name__})')
        continue
      seed = int((meta.get('best') or {}).get('seed', 0) or 0)
      if cfg.num_seeds > 1:
        params = jax.tree.map(lambda x: x[seed], params)
      return params, dict(meta, seed_index=seed, checkpoint=str(d / str(step)))
  if damaged:
    raise CheckpointError(f'{path}: no checkpoint reads (damaged: {"; ".join(damaged)}); '
                          'retrain, or restore the run directory from a copy')
  raise CheckpointError(f'{path} holds no finished checkpoint (expected a run directory '
                        'with checkpoints/best or checkpoints/last)')


def check_compatible(meta: dict, env) -> None:
  """Raises CheckpointError unless `env` has the obs shape/dtype and num_actions of
  the checkpoint `meta`."""
  spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  have = (tuple(spec.obs.shape), str(np.dtype(spec.obs.dtype)),
          int(getattr(env, 'num_actions', -1)))
  want = (tuple(meta['obs_shape']), str(meta['obs_dtype']), int(meta['num_actions']))
  if have != want:
    raise CheckpointError(
        f'the policy was trained on {meta.get("env_name")!r} with obs {want[0]} '
        f'{want[1]} and {want[2]} actions; this env has obs {have[0]} {have[1]} and '
        f'{have[2]} actions')
