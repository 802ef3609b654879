"""The host loop around a `Trainer`: progress, logs, evaluation, checkpoints, resume.

    from mjxnav import dqn
    result = dqn.train('turtlebot-env1', dqn.DQNConfig(total_steps=5_000_000, num_envs=2048),
                       out_dir='runs/env1')
    params, meta = dqn.load_policy('runs/env1')
    policy = dqn.greedy_policy(params, meta)       # a hier.LowLevelPolicy

## A run directory
    OUT/metrics.jsonl   one JSON line per chunk (train/*, eval/* when evaluated)
    OUT/tb/             the same scalars for TensorBoard (tensorboardX)
    OUT/checkpoints/    `last` and `best` (`mjxnav.dqn.checkpoint`)

## Resume
`resume=True` restores the newest `last` step that reads (a damaged one is skipped,
with a note). With the replay saved (`save_replay`) the run continues exactly:
bit-identical params to an uninterrupted run on the CPU. Without it, learning continues
from the saved params, optimizer, counters and key, but the envs are reset and (DQN) the
buffer starts empty: burn-in runs again before updates resume. metrics.jsonl lines (and
TensorBoard events) beyond the restored step are dropped; a best checkpoint newer than
it (a kill between a best save and the next `last` save) is kept and compared against.

## Several devices and processes (docs/SCALING.md)
Training runs on every device (`mjxnav.distributed.make_mesh()`); the state is
checkpointed with its sharding and restored onto the current mesh (any device count
that divides the per-device shares). With several processes every process runs this
loop: they check that they got the same configuration, all take part in the
(collective) steps and orbax saves, agree on stopping, and only process 0 writes
metrics.jsonl, TensorBoard events and the progress bar.

Saves are synchronous (a donated training state must not be read while the next chunk
runs). SIGINT/SIGTERM finish the current chunk, save and return (a second SIGINT aborts).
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
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from tensorboardX import SummaryWriter
from tqdm import tqdm

from mjxnav import config as config_lib
from mjxnav import distributed
from mjxnav.dqn import checkpoint as ckpt
from mjxnav.dqn.config import RESUMABLE_FIELDS, DQNConfig
from mjxnav.dqn.train import make_train
from mjxnav.dqn.trainer import REPLAY_FIELDS, STATE_FIELDS, TrainState, Trainer
from mjxnav.errors import CheckpointError, ConfigError

__all__ = ['train', 'TrainResult', 'saved_config', 'check_resumable', 'check_same_env_options',
           'read_metrics']


def _mean(x):
  a = np.asarray(x, np.float64)
  return float(np.nanmean(a)) if a.size and not np.all(np.isnan(a)) else float('nan')


# --------------------------------------------------------------------- configuration

def saved_config(out_dir: str | os.PathLike) -> DQNConfig | None:
  """The config of the newest readable `last` checkpoint of a run, or None."""
  meta = ckpt.latest_meta(Path(out_dir) / 'checkpoints' / 'last')
  return None if meta is None else config_lib.from_dict(DQNConfig, meta['config'])


def check_resumable(saved: DQNConfig, cfg: DQNConfig) -> None:
  """Raises ConfigError unless `cfg` differs from `saved` in `RESUMABLE_FIELDS` only
  (the others shape what was computed so far)."""
  changed = [f.name for f in dataclasses.fields(cfg)
             if getattr(cfg, f.name) != getattr(saved, f.name) and f.name not in RESUMABLE_FIELDS]
  if changed:
    raise ConfigError(
        f'cannot resume with changed {", ".join(changed)} (saved: ' +
        ', '.join(f'{k}={getattr(saved, k)!r}' for k in changed) +
        f'); only {", ".join(RESUMABLE_FIELDS)} may change. Start a new out_dir instead.')


def check_same_env_options(out, saved: dict, now: dict) -> None:
  """Raises ConfigError unless `now`'s 'env_kwargs' and 'eval_env_kwargs' are
  `saved`'s (a checkpoint's meta, a train-meta spec): with other env options a resume
  would go on as another run, with nothing to tell."""
  for k, flag in (('env_kwargs', '--env-set'), ('eval_env_kwargs', '--eval-env-set')):
    was, got = ckpt.jsonable(saved.get(k) or {}), ckpt.jsonable(now.get(k) or {})
    if was != got:
      raise ConfigError(f'{out} was trained with env options {was or "(none)"} ({flag}); '
                        f'resume with the same, not {got or "(none)"}')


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


# ----------------------------------------------------------------------------- train

@dataclasses.dataclass
class TrainResult:
  """What `train` returns."""
  out_dir: Path
  trainer: Trainer
  state: TrainState
  env_steps: int
  updates: int
  last_eval: dict | None
  best: dict | None
  interrupted: bool  # stopped before total_steps: by a signal or by the time limit
  restored_step: int = 0  # env steps of the checkpoint resumed from (0: a new run)
  signalled: bool = False  # stopped by SIGINT/SIGTERM (not by the time limit)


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


def _make_env(env, env_kwargs):
  if isinstance(env, str):
    from mjxnav import envs  # the registry: imported on use, to keep `import mjxnav.dqn` light
    return envs.make(env, **(env_kwargs or {})), env
  if env_kwargs:
    raise ConfigError('env_kwargs apply only to an env given by name')
  return env, getattr(env, 'name', type(env).__name__)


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


class _Run:
  """One `train` call's bookkeeping: its checkpoints, logs, best and counters."""

  def __init__(self, out: Path, cfg: DQNConfig, trainer: Trainer, env_meta: dict,
               log: Callable[[str], None] | None):
    self.out, self.cfg, self.trainer, self.env_meta, self.log = out, cfg, trainer, env_meta, log
    self.ckpt = ckpt.RunCheckpoints(out, cfg.keep_checkpoints)
    self.best: dict | None = None
    self.last_eval: dict | None = None
    self.last_eval_step = 0
    self.resume_count = 0
    self.primary = distributed.is_primary()
    self.writer = self.jsonl = None

  def meta(self, env_steps: int, **extra) -> dict:
    return {'format': ckpt.FORMAT_VERSION, **self.env_meta,
            'config': config_lib.to_dict(self.cfg), 'env_steps': env_steps, 'best': self.best,
            'eval': self.last_eval, **extra}

  # ---------------------------------------------------------------- start
  def start(self, key: jax.Array, resume: bool, env_obj, env_name: str) -> tuple[TrainState, int]:
    """The state to train from: restored from `last` (resume) or fresh; its env steps."""
    restored = self.ckpt.restore(lambda meta: self._abstract(meta, key, env_obj, env_name)
                                 ) if resume else None
    if restored is None:
      if resume and self.log:
        self.log(f'no finished checkpoint in {self.ckpt.last_dir}; starting a new run')
      if self.primary and (self.out / 'metrics.jsonl').exists():
        _truncate_jsonl(self.out / 'metrics.jsonl', -1)
      step, ts = 0, self.trainer.init(key)
    else:
      step, ts = self._resumed(restored, key)
    # A crash between a best save and the next `last` save leaves a best checkpoint newer
    # than the restored step. Keep it (a finished, evaluated policy) and compare against it.
    self.best = _better(self.best, self.ckpt.latest_best(), self.cfg.best_by)
    return ts, step

  def _abstract(self, meta: dict, key, env_obj, env_name: str) -> dict:
    ckpt.check_compatible(meta, env_obj)
    if meta.get('env_name') != env_name:
      raise CheckpointError(f'{self.ckpt.last_dir} was trained on env '
                            f'{meta.get("env_name")!r}, not {env_name!r}')
    check_same_env_options(self.out, meta, self.env_meta)
    fields = STATE_FIELDS + (REPLAY_FIELDS if meta['replay_saved'] else ())
    shapes = jax.eval_shape(self.trainer.init, key)
    full = jax.tree.map(lambda x, sh: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh),
                        shapes, self.trainer.state_sharding)
    return _present(full, fields)

  def _resumed(self, found: ckpt.Restored, key) -> tuple[int, TrainState]:
    step, meta, restored = found.step, found.meta, found.state
    self.resume_count = int(meta.get('resume_count', 0)) + 1
    if meta['replay_saved']:  # every field came from the checkpoint (None: PQN has none)
      ts = TrainState(**{**{f.name: None for f in dataclasses.fields(TrainState)}, **restored})
    else:  # fresh envs (and, DQN, an empty buffer: burn in again)
      fresh = self.trainer.init(jax.random.fold_in(key, self.resume_count))
      ts = fresh.replace(**restored)
      ts = ts.replace(fill=jnp.zeros_like(ts.fill))
    self.best = meta.get('best')
    self.last_eval_step = int(meta.get('last_eval_step', 0))
    env_steps = int(meta['env_steps'])
    if self.primary:
      _truncate_jsonl(self.out / 'metrics.jsonl', env_steps)
    if self.log:
      skipped = (f' (skipped the damaged {ckpt.summarize(found.skipped)}; a new save replaces '
                 f'{"it" if len(found.skipped) == 1 else "them"})' if found.skipped else '')
      self.log(f'resuming from {self.ckpt.last_dir / str(step)} at {env_steps:,} env '
               f'steps{skipped}')
    return env_steps, ts

  # ---------------------------------------------------------------- logs
  def open_logs(self, restored_step: int, resumed: bool) -> None:
    if not self.primary:
      return
    # Events after the restored step go, as metrics.jsonl keeps its lines up to it (a
    # new run in a used out_dir: all of them, as metrics.jsonl is emptied).
    # tensorboardX names event files by the second: a suffix keeps a writer opened in
    # the same second as the last one (a quick resume) from overwriting its file.
    self.writer = SummaryWriter(str(self.out / 'tb'),
                                purge_step=restored_step + 1 if resumed else 0,
                                filename_suffix=f'.{time.time_ns()}')
    self.jsonl = open(self.out / 'metrics.jsonl', 'a')

  def write(self, record: dict, env_steps: int) -> None:
    if not self.primary:
      return
    for k, v in record.items():
      if isinstance(v, float) and math.isfinite(v) and k != 'time':
        self.writer.add_scalar(k, v, env_steps)
    self.jsonl.write(json.dumps(ckpt.jsonable(record)) + '\n')
    self.jsonl.flush()
    self.writer.flush()

  def close(self) -> None:
    for f in (self.jsonl, self.writer):
      if f is not None:
        f.close()
    self.ckpt.close()

  # ---------------------------------------------------------------- eval and saves
  def evaluate(self, ts: TrainState, env_steps: int, key: jax.Array, record: dict) -> None:
    """A greedy evaluation into `record`; saves `best` when it is the best so far."""
    cfg = self.cfg
    ev = jax.device_get(self.trainer.evaluate(ts.params, key, cfg.eval_episodes))
    self.last_eval_step = env_steps
    succ = np.asarray(ev['success_rate'], np.float64).reshape(-1)
    ret = np.asarray(ev['return_mean'], np.float64).reshape(-1)
    # The best seed; on a tie the last.
    seed = max(reversed(range(len(succ))), key=lambda i: _rank(cfg.best_by, succ[i], ret[i]))
    self.last_eval = {k: _mean(v) for k, v in ev.items()}
    record.update({f'eval/{k}': v for k, v in self.last_eval.items()})
    if cfg.num_seeds > 1:
      record['eval/success_per_seed'] = succ.tolist()
      record['eval/return_per_seed'] = ret.tolist()
    cand = {'success_rate': float(succ[seed]), 'return_mean': float(ret[seed]),
            'env_steps': env_steps, 'seed': seed}
    if _better(self.best, cand, cfg.best_by) is cand:
      self.best = cand
      self.ckpt.save_best(env_steps, self.meta(env_steps), ts.params)

  def save(self, ts: TrainState, env_steps: int) -> None:
    cfg = self.cfg
    fields = STATE_FIELDS + (REPLAY_FIELDS if cfg.save_replay else ())
    meta = self.meta(env_steps, updates=int(np.asarray(ts.updates).reshape(-1)[0]),
                     replay_saved=bool(cfg.save_replay), last_eval_step=self.last_eval_step,
                     resume_count=self.resume_count, time=time.time())
    self.ckpt.save_last(env_steps, meta, ts.params, _present(ts, fields))


def _present(ts: TrainState, fields) -> dict:
  """The `fields` of `ts` that the learner has (PQN keeps no target, no buffer)."""
  return {f: getattr(ts, f) for f in fields if getattr(ts, f) is not None}


def _postfix(record: dict, last_eval: dict | None) -> dict:
  return {'sps': f"{record['steps_per_s']:.3g}", 'ret': f"{record['train/return_mean']:.3g}",
          'succ': f"{record['train/success_rate']:.2f}",
          **({'eval': f"{last_eval['success_rate']:.2f}"} if last_eval else {})}


def _env_meta(trainer: Trainer, env_name: str, env_kwargs: dict, eval_env_kwargs) -> dict:
  meta = {'env_name': env_name, 'env_kwargs': env_kwargs,
          'obs_shape': list(trainer.obs_shape), 'obs_dtype': str(trainer.obs_dtype),
          'num_actions': trainer.num_actions, 'episode_length': trainer.episode_length,
          'num_devices': trainer.num_devices, 'num_processes': jax.process_count()}
  if eval_env_kwargs:
    meta['eval_env_kwargs'] = dict(eval_env_kwargs)
  return meta


def train(env, config: DQNConfig | None = None, out_dir: str | os.PathLike = 'runs/dqn',
          resume: bool = False, *, env_kwargs: dict | None = None, progress: bool = True,
          callback: Callable[[dict, TrainState], None] | None = None,
          time_limit_s: float | None = None, mesh=None,
          log: Callable[[str], None] | None = None, eval_env=None,
          eval_env_kwargs: dict | None = None) -> TrainResult:
  """Trains a Q-learner (`config.algorithm`) on `env`, logging, evaluating and
  checkpointing into `out_dir`.

  Args:
    env: a registered env name (built with `mjxnav.envs.make(env, **env_kwargs)`) or an
      env object (raw, unwrapped).
    config: a `DQNConfig`; None = the saved one when resuming, else the defaults. When
      resuming, only `RESUMABLE_FIELDS` may differ from the saved config.
    out_dir: the run directory (see the module docstring).
    resume: continue from the newest readable checkpoint of `out_dir` (starts fresh when
      there is none). Without it, an `out_dir` that holds checkpoints is an error.
    env_kwargs: env config overrides (env given by name only).
    progress: show a tqdm bar.
    callback: `callback(record, ts)` after each chunk's logging (`record` = the
      metrics.jsonl line as a dict).
    time_limit_s: stop (evaluate, save, return as interrupted) after the first chunk
      that ends past this many seconds of wall time; `resume` continues.
    mesh: the devices (`make_train`; default every device).
    log: called with one-line notes (which checkpoint a resume starts from).
    eval_env: the env the periodic evaluations play, which pick the best checkpoint
      (raw, unwrapped; default the training env).
    eval_env_kwargs: instead of `eval_env`, for an env given by name: overrides of
      `env_kwargs` for the evaluations' env (e.g. `{'random_start_fraction': 0}`);
      recorded in the checkpoints' meta.
  Returns:
    `TrainResult` (the final `TrainState`, counters, last and best eval).
  Raises:
    ConfigError: a bad config, an env that does not fit, or a resume with changed
      shape-defining fields or env options (`env_kwargs`, `eval_env_kwargs`).
    CheckpointError: resuming from a checkpoint of another env, or none that restores.
  """
  out = Path(out_dir)
  if out.exists() and not out.is_dir():
    raise ConfigError(f'out_dir {out} exists and is not a directory; choose another')
  last_dir, best_dir = out / 'checkpoints' / 'last', out / 'checkpoints' / 'best'
  saved = saved_config(out) if resume else None
  if not resume and (ckpt.latest_meta(last_dir) or ckpt.latest_meta(best_dir)):
    raise ConfigError(f'{out} already holds checkpoints; pass resume=True (--resume) to '
                      'continue, or choose another out_dir')
  if eval_env_kwargs and eval_env is not None:
    raise ConfigError('give eval_env or eval_env_kwargs, not both')
  if eval_env_kwargs and not isinstance(env, str):
    raise ConfigError('eval_env_kwargs apply only to an env given by name; pass eval_env')
  cfg = config or saved or DQNConfig()
  if saved is not None:
    check_resumable(saved, cfg)
  env_obj, env_name = _make_env(env, env_kwargs)
  if not isinstance(getattr(env_obj, 'num_actions', None), int):
    raise ConfigError(f'env {env_name!r} has continuous actions and the Q-learners pick '
                      'discrete ones: train a meta-policy over its behaviours instead '
                      f'(mjxnav train-meta --env {env_name} --low ...)')
  if eval_env_kwargs:
    eval_env, _ = _make_env(env, {**(env_kwargs or {}), **eval_env_kwargs})
  distributed.check_same({'config': config_lib.to_dict(cfg), 'env': env_name,
                          'env_kwargs': dict(env_kwargs or {}), 'resume': bool(resume)})
  trainer = make_train(env_obj, cfg, mesh, eval_env=eval_env)
  out.mkdir(parents=True, exist_ok=True)
  run = _Run(out, cfg, trainer, _env_meta(trainer, env_name, dict(env_kwargs or {}),
                                          eval_env_kwargs), log)
  try:
    return _loop(run, env_obj, env_name, resume, progress, callback, time_limit_s)
  finally:
    run.close()


def _loop(run: _Run, env_obj, env_name: str, resume: bool, progress: bool, callback,
          time_limit_s) -> TrainResult:
  cfg, trainer = run.cfg, run.trainer
  ts, restored_step = run.start(jax.random.PRNGKey(cfg.seed), resume, env_obj, env_name)
  run.open_logs(restored_step, resumed=run.resume_count > 0)
  bar = tqdm(total=cfg.total_steps, initial=min(restored_step, cfg.total_steps), unit='step',
             unit_scale=True, disable=not (progress and run.primary), dynamic_ncols=True)
  eval_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0x5EED)
  env_steps = last_ckpt_step = restored_step
  interrupted = signalled = False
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
        record.update({f'train/{k}': _mean(v) for k, v in m.items()
                       if k not in ('env_steps', 'updates')})
        # Every process must take the same branches (evaluations and saves are
        # collectives): they agree on the time limit and on stop signals.
        out_of_time = distributed.any_process(
            time_limit_s is not None and time.perf_counter() - started >= time_limit_s)
        if cfg.eval_episodes and (env_steps - run.last_eval_step >= cfg.eval_every
                                  or env_steps >= cfg.total_steps or out_of_time):
          run.evaluate(ts, env_steps, jax.random.fold_in(eval_key, env_steps // cfg.steps_per_chunk),
                       record)
        run.write(record, env_steps)
        bar.update(min(env_steps, cfg.total_steps) - bar.n)
        bar.set_postfix(_postfix(record, run.last_eval), refresh=False)
        if callback is not None:
          callback(record, ts)
        signalled = distributed.any_process(flag.stop)
        if signalled or out_of_time:
          interrupted = True
          break
        if env_steps - last_ckpt_step >= cfg.checkpoint_every:
          run.save(ts, env_steps)
          last_ckpt_step = env_steps
      run.save(ts, env_steps)
  finally:
    bar.close()
  return TrainResult(out_dir=run.out, trainer=trainer, state=ts, env_steps=env_steps,
                     updates=int(np.asarray(ts.updates).reshape(-1)[0]),
                     last_eval=run.last_eval, best=run.best, interrupted=interrupted,
                     restored_step=restored_step, signalled=signalled)
