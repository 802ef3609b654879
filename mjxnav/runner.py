"""The host loop around `mjxnav.dqn`: progress, logs, evaluation, checkpoints, resume.

    from mjxnav import runner
    result = runner.train('turtlebot-env1', out_dir='runs/env1',
                          overrides=['total_steps=5e6', 'num_envs=2048'])
    params, meta = runner.load_policy('runs/env1')
    policy = runner.greedy_policy(params, meta)       # a hier.LowLevelPolicy

## A run directory
    OUT/metrics.jsonl            one JSON line per chunk (train/*, eval/* when evaluated)
    OUT/tb/                      the same scalars for TensorBoard (tensorboardX)
    OUT/checkpoints/last/STEP/   the last `keep_checkpoints` saves (STEP = env steps)
    OUT/checkpoints/best/STEP/   the best eval so far (`DQNConfig.best_by`: success rate, then
                                 return; or return, then success rate)

Each checkpoint holds `meta` (JSON: config, env name, obs shape/dtype, num_actions,
counters, eval results), `params` (the online params) and, in `last`, `state`:
params, target params, optimizer state, counters and the PRNG key, plus the replay
buffer and the env states when `save_replay=True`.

## Resume
`resume=True` restores the latest finished checkpoint of `last`. With the replay saved
the run continues exactly (bit-identical params to an uninterrupted run on CPU).
Without it, learning continues from the saved params, optimizer, counters and key, but
the buffer starts empty and the envs are reset: burn-in runs again before updates
resume (epsilon continues from the saved env-step count). metrics.jsonl lines (and
TensorBoard events) beyond the restored step are dropped; a best checkpoint newer than
it (a kill between a best save and the next `last` save) is kept and compared against.

## Several devices and processes (docs/SCALING.md)
Training runs on every device (`mjxnav.distributed.make_mesh()`); the state is
checkpointed with its sharding and restored onto the current mesh (any device count
that divides num_envs and batch_size). With several processes (`jax.distributed`)
every process runs this loop: they check that they got the same configuration, all
take part in the (collective) steps and orbax saves, agree on stopping, and only
process 0 writes metrics.jsonl, TensorBoard events and the progress bar.

Saves are synchronous (a donated training state must not be read while the next chunk
runs) and orbax writes each one to a temporary directory renamed on completion, so a
crash mid-save leaves no checkpoint that restores: only finished steps are listed.
SIGINT/SIGTERM finish the current chunk, save and return (a second SIGINT aborts).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import config as config_lib
from mjxnav import distributed
from mjxnav import dqn
from mjxnav.errors import CheckpointError, ConfigError

__all__ = ['train', 'TrainResult', 'load_policy', 'check_compatible', 'greedy_policy',
           'GreedyPolicy', 'evaluate_policy', 'resolve_config']

FORMAT_VERSION = 1
_STATE_FIELDS = ('params', 'target_params', 'opt_state', 'key', 'iteration', 'updates',
                 'last_sync', 'fill', 'episodes')
_REPLAY_FIELDS = ('buffer_state', 'env_state')


def _ocp():
  import orbax.checkpoint as ocp
  return ocp


def _manager(path: Path, keep: int | None, read_only: bool = False):
  ocp = _ocp()
  import logging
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


def _env_meta(trainer: dqn.Trainer, env_name: str, env_kwargs: dict) -> dict:
  return {'env_name': env_name, 'env_kwargs': env_kwargs,
          'obs_shape': list(trainer.obs_shape), 'obs_dtype': str(trainer.obs_dtype),
          'num_actions': trainer.num_actions, 'episode_length': trainer.episode_length}


def _replicated(tree):
  dev = distributed.replicated()
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=dev), tree)


def _abstract(tree):
  """Restore targets: the shapes, dtypes and shardings of `tree`'s arrays."""
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding),
                      tree)


def _jsonable(x):
  if isinstance(x, dict):
    return {k: _jsonable(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [_jsonable(v) for v in x]
  a = np.asarray(x)
  if a.ndim == 0:
    v = a.item()
    if isinstance(v, float) and not math.isfinite(v):
      return None
    return v
  return [_jsonable(v) for v in a]


def _mean(x):
  a = np.asarray(x, np.float64)
  return float(np.nanmean(a)) if a.size and not np.all(np.isnan(a)) else float('nan')


# --------------------------------------------------------------------- configuration

def resolve_config(out_dir: str | os.PathLike | None, resume: bool,
                   config: dqn.DQNConfig | None = None,
                   overrides: Sequence[str] = ()) -> dqn.DQNConfig:
  """The config of a run: `config` (or the saved one when resuming, else defaults)
  with `key=value` overrides applied.

  Raises:
    ConfigError: a bad override, or (resuming) a change to a field that shapes what
      was computed (only `dqn.RESUMABLE_FIELDS` may change).
  """
  saved = None
  if resume and out_dir is not None:
    meta = _latest_meta(Path(out_dir) / 'checkpoints' / 'last')
    if meta is not None:
      saved = config_lib.from_dict(dqn.DQNConfig, meta['config'])
  base = config or saved or dqn.DQNConfig()
  cfg = config_lib.apply_overrides(base, list(overrides))
  if saved is not None:
    changed = [f.name for f in dataclasses.fields(cfg)
               if getattr(cfg, f.name) != getattr(saved, f.name)
               and f.name not in dqn.RESUMABLE_FIELDS]
    if changed:
      raise ConfigError(
          f'cannot resume with changed {", ".join(changed)} (saved: ' +
          ', '.join(f'{k}={getattr(saved, k)!r}' for k in changed) +
          f'); only {", ".join(dqn.RESUMABLE_FIELDS)} may change. Start a new out_dir '
          'instead.')
  return cfg


def _latest_meta(path: Path) -> dict | None:
  if not path.is_dir():
    return None
  mngr = _manager(path, None, read_only=True)
  step = mngr.latest_step()
  if step is None:
    return None
  ocp = _ocp()
  try:
    return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))['meta']
  except Exception as e:  # noqa: BLE001 - orbax raises many kinds
    raise CheckpointError(f'checkpoint {path / str(step)} is unreadable ({e}); delete it '
                          'to fall back to an earlier one') from None


# ----------------------------------------------------------------------------- train

class _NullWriter:
  """Stands in for the log writers on processes other than 0."""

  def __getattr__(self, name):
    return lambda *args, **kwargs: None


@dataclasses.dataclass
class TrainResult:
  """What `train` returns."""
  out_dir: Path
  trainer: dqn.Trainer
  state: dqn.TrainState
  env_steps: int
  updates: int
  last_eval: dict | None
  best: dict | None
  interrupted: bool
  restored_step: int = 0  # env steps of the checkpoint resumed from (0: a new run)


class _StopFlag:
  """SIGINT/SIGTERM set a flag (the loop saves and returns); a 2nd SIGINT aborts."""

  def __init__(self):
    self.stop = False
    self._old = {}

  def __enter__(self):
    if threading.current_thread() is threading.main_thread():
      for sig in (signal.SIGINT, signal.SIGTERM):
        self._old[sig] = signal.signal(sig, self._handle)
    return self

  def _handle(self, signum, frame):
    if self.stop and signum == signal.SIGINT:
      raise KeyboardInterrupt
    self.stop = True

  def __exit__(self, *exc):
    for sig, old in self._old.items():
      signal.signal(sig, old)
    return False


def check_same_env_options(out, saved: dict, now: dict) -> None:
  """Raises ConfigError unless `now`'s 'env_kwargs' and 'eval_env_kwargs' are
  `saved`'s (a checkpoint's meta, a train-meta spec): with other env options a resume
  would go on as another run, with nothing to tell."""
  for k, flag in (('env_kwargs', '--env-set'), ('eval_env_kwargs', '--eval-env-set')):
    was, got = _jsonable(saved.get(k) or {}), _jsonable(now.get(k) or {})
    if was != got:
      raise ConfigError(f'{out} was trained with env options {was or "(none)"} ({flag}); '
                        f'resume with the same, not {got or "(none)"}')


def _make_env(env, env_kwargs):
  if isinstance(env, str):
    from mjxnav import envs
    return envs.make(env, **(env_kwargs or {})), env
  if env_kwargs:
    raise ConfigError('env_kwargs apply only to an env given by name')
  return env, getattr(env, 'name', type(env).__name__)


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
  """The rows of a run's metrics.jsonl (one per chunk), skipping a line cut by a crash.

  Raises CheckpointError when the directory has no metrics.jsonl (not a training run).
  """
  path = Path(run_dir) / 'metrics.jsonl'
  if not path.exists():
    raise CheckpointError(f'{run_dir} has no metrics.jsonl: not a `mjxnav train` or '
                          '`train-meta` run directory')
  rows = []
  for line in path.read_text().splitlines():
    try:
      rows.append(json.loads(line))
    except json.JSONDecodeError:
      pass
  return rows


def _truncate_jsonl(path: Path, max_step: int) -> None:
  if not path.exists():
    return
  keep = []
  for line in path.read_text().splitlines():
    try:
      if json.loads(line).get('env_steps', 0) <= max_step:
        keep.append(line)
    except json.JSONDecodeError:
      pass  # a line cut by a crash
  tmp = path.with_suffix('.jsonl.tmp')
  tmp.write_text(''.join(line + '\n' for line in keep))
  os.replace(tmp, path)


def train(env, config: dqn.DQNConfig | None = None,
          out_dir: str | os.PathLike = 'runs/dqn', resume: bool = False, *,
          overrides: Sequence[str] = (), env_kwargs: dict | None = None,
          progress: bool = True,
          callback: Callable[[dict, dqn.TrainState], None] | None = None,
          time_limit_s: float | None = None, mesh=None,
          log: Callable[[str], None] | None = None, eval_env=None,
          eval_env_kwargs: dict | None = None) -> TrainResult:
  """Trains a DQN on `env`, logging, evaluating and checkpointing into `out_dir`.

  Args:
    env: a registered env name (built with `mjxnav.envs.make(env, **env_kwargs)`) or an
      env object (raw, unwrapped).
    config: a `DQNConfig`; None = the saved one when resuming, else the defaults.
    out_dir: the run directory (see the module docstring).
    resume: continue from the latest checkpoint of `out_dir` (starts fresh when there
      is none). Without it, an `out_dir` that holds checkpoints is an error.
    overrides: `key=value` strings applied to the config (the CLI's --set, --steps ..).
    env_kwargs: env config overrides (env given by name only).
    progress: show a tqdm bar.
    callback: `callback(record, ts)` after each chunk's logging (`record` = the
      metrics.jsonl line as a dict).
    time_limit_s: stop (evaluate, save, return as interrupted) after the first chunk
      that ends past this many seconds of wall time; `resume` continues.
    mesh: the devices (`dqn.make_train`; default every device).
    log: called with one-line notes (which checkpoint a resume starts from).
    eval_env: the env the periodic evaluations play, which pick the best checkpoint
      (raw, unwrapped; default the training env; `dqn.make_train`).
    eval_env_kwargs: instead of `eval_env`, for an env given by name: overrides of
      `env_kwargs` for the evaluations' env (e.g. `{'random_start_fraction': 0}`);
      recorded in the checkpoints' meta.
  Returns:
    `TrainResult` (the final `TrainState`, counters, last and best eval).
  Raises:
    ConfigError: bad config or overrides, an env that does not fit, or a resume with
      changed shape-defining fields or env options (`env_kwargs`, `eval_env_kwargs`).
    CheckpointError: resuming from a checkpoint of another env, or one unreadable.
  """
  out = Path(out_dir)
  if out.exists() and not out.is_dir():
    raise ConfigError(f'out_dir {out} exists and is not a directory; choose another')
  last_dir, best_dir = out / 'checkpoints' / 'last', out / 'checkpoints' / 'best'
  has_ckpt = _latest_meta(last_dir) is not None
  if not resume and (has_ckpt or _latest_meta(best_dir) is not None):
    raise ConfigError(f'{out} already holds checkpoints; pass resume=True (--resume) to '
                      'continue, or choose another out_dir')
  if eval_env_kwargs and eval_env is not None:
    raise ConfigError('give eval_env or eval_env_kwargs, not both')
  if eval_env_kwargs and not isinstance(env, str):
    raise ConfigError('eval_env_kwargs apply only to an env given by name; pass eval_env')
  cfg = resolve_config(out, resume and has_ckpt, config, overrides)
  env_obj, env_name = _make_env(env, env_kwargs)
  if eval_env_kwargs:
    eval_env, _ = _make_env(env, {**(env_kwargs or {}), **eval_env_kwargs})
  distributed.check_same({'config': config_lib.to_dict(cfg), 'env': env_name,
                          'env_kwargs': dict(env_kwargs or {}), 'resume': bool(resume)})
  trainer = dqn.make_train(env_obj, cfg, mesh, eval_env=eval_env)
  env_meta = _env_meta(trainer, env_name, dict(env_kwargs or {}))
  if eval_env_kwargs:
    env_meta['eval_env_kwargs'] = dict(eval_env_kwargs)
  env_meta.update(num_devices=trainer.num_devices, num_processes=jax.process_count())
  primary = distributed.is_primary()
  out.mkdir(parents=True, exist_ok=True)
  last_mngr = _manager(last_dir, cfg.keep_checkpoints)
  best_mngr = _manager(best_dir, 1)
  ocp = _ocp()

  key = jax.random.PRNGKey(cfg.seed)
  best = None
  last_eval_step = 0
  resume_count = 0
  if resume and has_ckpt:
    step = last_mngr.latest_step()
    meta = last_mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))['meta']
    check_compatible(meta, env_obj)
    if meta.get('env_name') != env_name:
      raise CheckpointError(f'{last_dir} was trained on env {meta.get("env_name")!r}, '
                            f'not {env_name!r}')
    check_same_env_options(out, meta, env_meta)
    resume_count = int(meta.get('resume_count', 0)) + 1
    fields = _STATE_FIELDS + (_REPLAY_FIELDS if meta['replay_saved'] else ())
    if meta['replay_saved']:
      # Every field comes from the checkpoint: its shapes and shardings suffice as
      # targets, without a fresh buffer on the device beside the restored one.
      shapes = jax.eval_shape(trainer.init, jax.random.fold_in(key, resume_count))
      fresh = jax.tree.map(lambda x, sh: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh),
                           shapes, trainer.state_sharding)
    else:
      fresh = trainer.init(jax.random.fold_in(key, resume_count))
    abstract = _abstract({f: getattr(fresh, f) for f in fields})
    try:
      restored = last_mngr.restore(
          step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))['state']
    except Exception as e:  # noqa: BLE001
      raise CheckpointError(f'cannot restore {last_dir / str(step)} ({e}); delete it to '
                            'fall back to an earlier one') from None
    ts = fresh.replace(**restored)
    if not meta['replay_saved']:
      ts = ts.replace(fill=jnp.zeros_like(ts.fill))  # empty buffer: burn in again
    best = meta.get('best')
    last_eval_step = int(meta.get('last_eval_step', 0))
    restored_step = int(meta['env_steps'])
    if primary:
      _truncate_jsonl(out / 'metrics.jsonl', restored_step)
    del fresh
    if log:
      log(f'resuming from {last_dir / str(step)} at {restored_step:,} env steps')
  else:
    ts = trainer.init(key)
    restored_step = 0
    if primary and (out / 'metrics.jsonl').exists():
      _truncate_jsonl(out / 'metrics.jsonl', -1)
    if resume and log:
      log(f'no finished checkpoint in {last_dir}; starting a new run')
  # A crash between a best save and the next `last` save leaves a best checkpoint newer
  # than the restored step. Keep it (it is a finished, evaluated policy) and compare
  # against it, so a rerun neither forgets it nor saves over its step.
  best = _better(best, _latest_best(best_mngr), cfg.best_by)

  # Logs: process 0 only (the metrics are the same, aggregated over all devices).
  writer, jsonl = _NullWriter(), _NullWriter()
  if primary:
    from tensorboardX import SummaryWriter
    # Events after the restored step go, as metrics.jsonl keeps its lines up to it (a
    # new run in a used out_dir: all of them, as metrics.jsonl is emptied).
    writer = SummaryWriter(str(out / 'tb'),
                           purge_step=restored_step + 1 if resume and has_ckpt else 0)
    jsonl = open(out / 'metrics.jsonl', 'a')
  from tqdm.auto import tqdm
  bar = tqdm(total=cfg.total_steps, initial=min(restored_step, cfg.total_steps),
             unit='step', unit_scale=True, disable=not (progress and primary),
             dynamic_ncols=True)
  eval_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0x5EED)
  env_steps = restored_step
  last_ckpt_step = restored_step
  last_eval = None
  interrupted = False

  def save(ts, env_steps, last_eval):
    meta = {'format': FORMAT_VERSION, **env_meta, 'config': config_lib.to_dict(cfg),
            'env_steps': env_steps, 'updates': int(np.asarray(ts.updates).reshape(-1)[0]),
            'replay_saved': bool(cfg.save_replay), 'best': best,
            'last_eval_step': last_eval_step, 'eval': last_eval,
            'resume_count': resume_count, 'time': time.time()}
    fields = _STATE_FIELDS + (_REPLAY_FIELDS if cfg.save_replay else ())
    state = {f: getattr(ts, f) for f in fields}
    if last_mngr.latest_step() == env_steps:
      return meta
    last_mngr.save(env_steps, args=ocp.args.Composite(
        meta=ocp.args.JsonSave(_jsonable(meta)), params=ocp.args.StandardSave(ts.params),
        state=ocp.args.StandardSave(state)), force=True)
    last_mngr.wait_until_finished()
    return meta

  started = time.perf_counter()
  try:
    with _StopFlag() as flag:
      while env_steps < cfg.total_steps:
        t0 = time.perf_counter()
        ts, m = trainer.run_chunk(ts)
        m = jax.device_get(m)
        dt = time.perf_counter() - t0
        env_steps = trainer.env_steps(ts)
        record = {'env_steps': env_steps, 'updates': int(np.asarray(m['updates']).reshape(-1)[0]),
                  'time': time.time(), 'steps_per_s': cfg.steps_per_chunk * cfg.num_seeds / dt}
        for k, v in m.items():
          if k not in ('env_steps', 'updates'):
            record[f'train/{k}'] = _mean(v)
        # Every process must take the same branches (evaluations and saves are
        # collectives): they agree on the time limit and on stop signals.
        out_of_time = distributed.any_process(
            time_limit_s is not None and time.perf_counter() - started >= time_limit_s)
        if (env_steps - last_eval_step >= cfg.eval_every or env_steps >= cfg.total_steps
            or out_of_time):
          ek = jax.random.fold_in(eval_key, env_steps // cfg.steps_per_chunk)
          ev = jax.device_get(trainer.evaluate(ts.params, ek, cfg.eval_episodes))
          last_eval_step = env_steps
          succ = np.asarray(ev['success_rate'], np.float64).reshape(-1)
          ret = np.asarray(ev['return_mean'], np.float64).reshape(-1)
          # The best seed; on a tie the last, as before.
          seed = max(reversed(range(len(succ))),
                     key=lambda i: _rank(cfg.best_by, succ[i], ret[i]))
          last_eval = {k: _mean(v) for k, v in ev.items()}
          for k, v in last_eval.items():
            record[f'eval/{k}'] = v
          if cfg.num_seeds > 1:
            record['eval/success_per_seed'] = succ.tolist()
            record['eval/return_per_seed'] = ret.tolist()
          cand = {'success_rate': float(succ[seed]), 'return_mean': float(ret[seed]),
                  'env_steps': env_steps, 'seed': seed}
          if _better(best, cand, cfg.best_by) is cand:
            best = cand
            meta = {'format': FORMAT_VERSION, **env_meta, 'config': config_lib.to_dict(cfg),
                    'env_steps': env_steps, 'best': best, 'eval': last_eval}
            if env_steps in best_mngr.all_steps():  # left by a run that crashed
              best_mngr.delete(env_steps)
            best_mngr.save(env_steps, args=ocp.args.Composite(
                meta=ocp.args.JsonSave(_jsonable(meta)),
                params=ocp.args.StandardSave(ts.params)), force=True)
            best_mngr.wait_until_finished()
        for k, v in record.items():
          if isinstance(v, float) and math.isfinite(v) and k not in ('time',):
            writer.add_scalar(k, v, env_steps)
        jsonl.write(json.dumps(_jsonable(record)) + '\n')
        jsonl.flush()
        writer.flush()
        bar.update(min(env_steps, cfg.total_steps) - bar.n)
        bar.set_postfix({'sps': f"{record['steps_per_s']:.3g}",
                         'ret': f"{record['train/return_mean']:.3g}",
                         'succ': f"{record['train/success_rate']:.2f}",
                         **({'eval': f"{last_eval['success_rate']:.2f}"} if last_eval else {})},
                        refresh=False)
        if callback is not None:
          callback(record, ts)
        if distributed.any_process(flag.stop) or out_of_time:
          interrupted = True
          break
        if env_steps - last_ckpt_step >= cfg.checkpoint_every:
          save(ts, env_steps, last_eval)
          last_ckpt_step = env_steps
      save(ts, env_steps, last_eval)
  finally:
    bar.close()
    jsonl.close()
    writer.close()
    last_mngr.close()
    best_mngr.close()
  return TrainResult(out_dir=out, trainer=trainer, state=ts, env_steps=env_steps,
                     updates=int(np.asarray(ts.updates).reshape(-1)[0]),
                     last_eval=last_eval, best=best, interrupted=interrupted,
                     restored_step=restored_step)


def _rank(best_by: str, success_rate: float, return_mean: float) -> tuple[float, float]:
  """What an evaluation is ranked by (`DQNConfig.best_by`), the larger the better."""
  if best_by == 'success':
    return (success_rate, return_mean)
  return (return_mean, success_rate)


def _better(a: dict | None, b: dict | None, best_by: str) -> dict | None:
  """The better of two `best` records (`_rank`); `a` on a tie."""
  if a is None or b is None:
    return a or b
  key = lambda r: _rank(best_by, r['success_rate'], r['return_mean'])
  return b if key(b) > key(a) else a


def _latest_best(mngr) -> dict | None:
  """The `best` record of the latest finished checkpoint of a best manager, or None."""
  step = mngr.latest_step()
  if step is None:
    return None
  try:
    meta = mngr.restore(step, args=_ocp().args.Composite(meta=_ocp().args.JsonRestore()))
    return meta['meta'].get('best')
  except Exception:  # noqa: BLE001 - unreadable: ignore it, the next best replaces it
    return None


# ------------------------------------------------------------------------- policies

def _find_manager_dirs(path: Path) -> list[Path]:
  cands = [path / 'checkpoints' / 'best', path / 'checkpoints' / 'last', path / 'best',
           path / 'last', path]
  return [p for p in cands if p.is_dir()]


def load_policy(path: str | os.PathLike, which: str = 'best') -> tuple[Any, dict]:
  """Loads the greedy policy's params from a run directory.

  Args:
    path: a run's out_dir, or its `checkpoints/best` or `checkpoints/last` directory.
    which: 'best' (by eval success; falls back to 'last') or 'last'.
  Returns:
    (params of ONE agent (the best seed when num_seeds > 1), meta dict: env_name,
    obs_shape, obs_dtype, num_actions, episode_length, config (dict), env_steps,
    best, eval, and `seed_index`).
  Raises:
    CheckpointError: `path` is missing, holds no finished checkpoint, or is corrupt.
  """
  if which not in ('best', 'last'):
    raise ConfigError(f"which must be 'best' or 'last', got {which!r}")
  path = Path(path)
  if not path.exists():
    raise CheckpointError(f'no checkpoint directory {path}')
  dirs = _find_manager_dirs(path)
  if which == 'last':
    dirs = [d for d in dirs if d.name != 'best']
  ocp = _ocp()
  for d in dirs:
    try:
      mngr = _manager(d, None, read_only=True)
      step = mngr.latest_step()
    except Exception:  # noqa: BLE001 - not a checkpoint directory
      continue
    if step is None:
      continue
    try:
      meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))['meta']
      cfg = config_lib.from_dict(dqn.DQNConfig, meta['config'])
      net = dqn.make_network(cfg, meta['num_actions'], len(meta['obs_shape']))
      dummy = jnp.zeros((1, *meta['obs_shape']), meta['obs_dtype'])
      abstract = jax.eval_shape(net.init, jax.random.PRNGKey(0), dummy)
      if cfg.num_seeds > 1:
        abstract = jax.tree.map(
            lambda x: jax.ShapeDtypeStruct((cfg.num_seeds,) + x.shape, x.dtype), abstract)
      params = mngr.restore(step, args=ocp.args.Composite(
          params=ocp.args.StandardRestore(_replicated(abstract))))['params']
    except CheckpointError:
      raise
    except Exception as e:  # noqa: BLE001 - orbax/json/shape errors: corrupt
      raise CheckpointError(f'checkpoint {d / str(step)} is corrupt or not a DQN policy: '
                            f'{type(e).__name__}: {e}') from None
    seed = int((meta.get('best') or {}).get('seed', 0) or 0)
    if cfg.num_seeds > 1:
      params = jax.tree.map(lambda x: x[seed], params)
    meta = dict(meta, seed_index=seed, checkpoint=str(d / str(step)))
    return params, meta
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


@dataclasses.dataclass(frozen=True)
class GreedyPolicy:
  """argmax_a Q(obs, a): a `mjxnav.hier.LowLevelPolicy` (stateless, unbatched)."""
  name: str
  network: dqn.QNetwork
  params: Any

  def init(self, key: jax.Array):
    del key
    return ()

  def act(self, pstate, obs, key):
    """obs: one observation (*obs_shape); returns (int32 scalar action, pstate)."""
    del key
    q = self.network.apply(self.params, obs)
    return jnp.argmax(q, axis=-1).astype(jnp.int32), pstate

  def q_values(self, obs):
    return self.network.apply(self.params, obs)


def greedy_policy(params, meta: dict, name: str | None = None) -> GreedyPolicy:
  """The greedy policy of `load_policy`'s (params, meta)."""
  cfg = config_lib.from_dict(dqn.DQNConfig, meta['config'])
  net = dqn.make_network(cfg, meta['num_actions'], len(meta['obs_shape']))
  return GreedyPolicy(name=name or f'dqn:{meta.get("env_name", "?")}', network=net,
                      params=params)


def evaluate_policy(env, policy_dir: str | os.PathLike, num_episodes: int = 256,
                    seed: int = 0, episode_length: int | None = None,
                    env_kwargs: dict | None = None) -> dict:
  """Greedy evaluation of a saved policy (the CLI's `mjxnav eval`).

  Args:
    env: registered name or env object; checked against the checkpoint.
    policy_dir: run directory (see `load_policy`).
    num_episodes: episodes from fresh resets (`split(PRNGKey(seed), num_episodes)`).
    episode_length: time limit; None = `env_kwargs['episode_length']` if given (what
      `mjxnav eval --env-set episode_length=N` sets), else the policy's training limit.
  Returns:
    dict of floats: return_mean, return_std, success_rate, length_mean,
    collision_rate, fault_rate, plus env_steps (of the checkpoint) and checkpoint.
  """
  if num_episodes < 1:
    raise ConfigError(f'num_episodes must be >= 1, got {num_episodes}')
  params, meta = load_policy(policy_dir)
  env_obj, _ = _make_env(env, env_kwargs)
  check_compatible(meta, env_obj)
  policy = greedy_policy(params, meta)
  T = int(episode_length or (env_kwargs or {}).get('episode_length') or meta['episode_length'])
  ev = dqn.make_evaluate(dqn.EpisodeWrapper(env_obj, T, action_repeat=1),
                         policy.network.apply, T)
  res = jax.jit(ev, static_argnums=2)(params, jax.random.PRNGKey(seed), int(num_episodes))
  out = {k: float(v) for k, v in jax.device_get(res).items()}
  out.update(env_steps=int(meta['env_steps']), checkpoint=meta['checkpoint'])
  return out
