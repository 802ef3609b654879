"""The jobs users run, as typed configs and one function each: train a low-level
policy, train a meta-policy, evaluate the table. The command line, the demo, the
reproduction and the notebook all call these.

    from mjxnav import app, dqn
    app.train_low(app.LowRun('turtlebot-env1', 'runs/pi1', dqn.DQNConfig(num_envs=2048)))
    spec = hier.MetaSpec('turtlebot-compound', low=('runs/pi1', 'runs/pi2'), n_steps=2)
    app.train_meta(app.MetaRun(spec, 'runs/meta', dqn.DQNConfig(discount_mode='smdp')))
    app.eval_table(app.TableRun('turtlebot-compound', 'runs/table', meta='runs/meta'))
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Callable, Mapping

from mjxnav import dqn, envs, evaluation
from mjxnav.config import Validated, field
from mjxnav.dqn import runner
from mjxnav.errors import ConfigError
from mjxnav.hier import MetaSpec


@dataclasses.dataclass(frozen=True)
class LowRun(Validated):
  """Training one low-level policy on a registered env.

  Attributes:
    env: the env's name; env_kwargs: its options (`mjxnav envs`, its config class).
    out: the run directory.
    config: the learner's `DQNConfig`.
    eval_env_kwargs: env options on top of `env_kwargs` for the periodic evaluations
      (which pick the best checkpoint), e.g. {'random_start_fraction': 0}.
    resume: continue from the newest checkpoint in `out`.
    time_limit_min: stop (evaluate, save) after this many minutes; resume continues.
  """
  env: str
  out: str
  config: dqn.DQNConfig = dqn.DQNConfig()
  env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  eval_env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  resume: bool = False
  time_limit_min: float | None = field(None, gt=0.0)


@dataclasses.dataclass(frozen=True)
class MetaRun(Validated):
  """Training a meta-policy that sequences low-level policies (`spec`)."""
  spec: MetaSpec
  out: str
  config: dqn.DQNConfig = dqn.DQNConfig(discount_mode='smdp')
  resume: bool = False
  time_limit_min: float | None = field(None, gt=0.0)


@dataclasses.dataclass(frozen=True)
class TableRun(Validated):
  """The paper's table, and optionally the same rows on other layouts and at other N.

  Attributes:
    env: the course's env; out: the output directory.
    meta: a train-meta run directory (the learned row); low: the low-level policies
      (default: the meta-policy's); single: a policy trained on the compound course.
    n_steps: N (default: the meta-policy's, else 10).
    episodes: per row; table_episodes: the paper's column; seed: the episodes' key.
    env_kwargs: env options on top of the meta-policy's training options.
    policies: only these rows (short names: learned, region, ahead, sight, single, pi1...).
    sweep_n: also these N (`sweep_n.md`); course_seeds: also these layouts
      (`sweep_layouts.md`); sweep_episodes: episodes per row in each (default
      min(episodes, 512)); n_sweep_episodes: in the N sweep, if not those; layout_batch: layouts played at once in the layout sweep
      (`evaluation.sweep_layouts`; a GPU wants thousands of episodes a batch).
    others: more learned meta-policies over the same low-level policies, as rows
      (row name -> train-meta run directory), paired against `meta`'s row.
    video: write the learned meta-policy's episode video, to `video_name` (.mp4 or .gif).
  """
  env: str
  out: str
  meta: str | None = None
  low: tuple[str, ...] = ()
  single: str | None = None
  n_steps: int | None = field(None, ge=1)
  episodes: int = field(1000, ge=1)
  table_episodes: int = field(10, ge=1)
  seed: int = field(0, ge=0)
  env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  policies: tuple[str, ...] | None = None
  sweep_n: tuple[int, ...] = field((), ge=1)
  course_seeds: tuple[int, ...] = field((), ge=0)
  sweep_episodes: int | None = field(None, ge=1)
  n_sweep_episodes: int | None = field(None, ge=1)
  layout_batch: int = field(1, ge=1)
  others: Mapping[str, str] = dataclasses.field(default_factory=dict)
  video: bool = True
  video_name: str = 'episode.mp4'

  def _check(self):
    if not self.low and not self.meta:
      raise ConfigError('give low-level policies (--low), or a meta-policy (--meta) whose '
                        'train-meta run names them')
    if len(set(self.sweep_n)) != len(self.sweep_n):
      raise ConfigError(f'TableRun.sweep_n values repeat: {self.sweep_n}')


def _minutes(limit: float | None) -> float | None:
  return None if limit is None else 60.0 * limit


def train_low(run: LowRun, *, progress: bool = True, log: Callable[[str], None] | None = None,
              callback=None) -> runner.TrainResult:
  """Trains a low-level policy (`LowRun`) and returns `dqn.train`'s result."""
  envs.spec(run.env)  # an unknown name fails before anything is built
  return dqn.train(run.env, run.config, run.out, run.resume, env_kwargs=dict(run.env_kwargs),
                   eval_env_kwargs=dict(run.eval_env_kwargs) or None, progress=progress,
                   time_limit_s=_minutes(run.time_limit_min), log=log, callback=callback)


def _check_meta_resume(out: Path, spec: MetaSpec) -> None:
  """A resumed meta-run must keep its low-level policies, N and env options."""
  saved = evaluation.read_meta_spec(out)
  if saved.low != spec.low or saved.n_steps != spec.n_steps:
    raise ConfigError(f'{out} was trained with --low {" ".join(saved.low)} --n-steps '
                      f'{saved.n_steps}; resume with the same')
  runner.check_same_env_options(out, saved.to_json(), spec.to_json())


def train_meta(run: MetaRun, *, progress: bool = True, log: Callable[[str], None] | None = None,
               callback=None) -> runner.TrainResult:
  """Trains a meta-policy (`MetaRun`); writes `meta_env.json` (its `MetaSpec`) into the
  run directory first, so that a run killed mid-way can be evaluated and resumed."""
  envs.spec(run.spec.env)
  out = Path(run.out)
  spec_path = out / 'meta_env.json'
  if run.resume and spec_path.exists():
    _check_meta_resume(out, run.spec)
  meta = evaluation.build_meta_env(run.spec)
  eval_meta = (evaluation.rebuild_meta_env(meta, run.spec.eval_env_kwargs)
               if run.spec.eval_env_kwargs else None)
  if not spec_path.exists():  # an existing one stays until training succeeds
    out.mkdir(parents=True, exist_ok=True)
    spec_path.write_text(json.dumps(run.spec.to_json(), indent=1))
  res = dqn.train(meta, run.config, out, run.resume, progress=progress,
                  time_limit_s=_minutes(run.time_limit_min), log=log, eval_env=eval_meta,
                  callback=callback)
  spec_path.write_text(json.dumps(run.spec.to_json(), indent=1))
  return res


def table_low(run: TableRun) -> tuple[str, ...]:
  """The low-level policies of a table: given, or those the meta-policy sequences."""
  return run.low or evaluation.read_meta_spec(run.meta).low


def check_table(run: TableRun) -> None:
  """What `eval_table` can check before any evaluation: the env can serve the asked
  sweeps (layouts need an env with layouts), the rows asked for exist."""
  spec = envs.spec(run.env)
  if run.course_seeds:
    evaluation.check_course_seeds(run.course_seeds, '--course-seeds')
    if not spec.layouts_as_data:
      # Does the env have layouts at all? (The hexapod's course has none.) Its config
      # says so before any model is built; the Turtlebot's layouts are data.
      envs.make(run.env, **{**dict(run.env_kwargs), 'course_seed': run.course_seeds[0]})
  if run.sweep_n:
    evaluation.check_sweep_policies(run.policies)


def eval_table(run: TableRun) -> dict:
  """The table (`evaluation.eval_table`), then the N sweep and the layout sweep if
  asked for. Returns the table's record, with 'files' listing what was written."""
  check_table(run)
  low = table_low(run)
  kwargs = dict(run.env_kwargs) or None
  policies = list(run.policies) if run.policies else None
  rec = evaluation.eval_table(run.env, low, run.meta, run.out, n_steps=run.n_steps,
                              single=run.single, episodes=run.episodes,
                              table_episodes=run.table_episodes, seed=run.seed,
                              env_kwargs=kwargs, video=run.video, policies=policies,
                              others=dict(run.others) or None, video_name=run.video_name)
  sweep_episodes = run.sweep_episodes or min(run.episodes, 512)
  out = Path(run.out)
  if run.sweep_n:
    evaluation.sweep_n(run.env, low, run.meta, run.out, run.sweep_n,
                       episodes=run.n_sweep_episodes or sweep_episodes,
                       seed=run.seed, env_kwargs=kwargs, policies=policies)
    rec['files'] += [str(out / 'sweep_n.md'), str(out / 'sweep_n.png')]
  if run.course_seeds:
    evaluation.sweep_layouts(run.env, low, run.meta, run.out, run.course_seeds,
                             single=run.single, episodes=sweep_episodes, seed=run.seed,
                             env_kwargs=kwargs, n_steps=run.n_steps, policies=policies,
                             layout_batch=run.layout_batch)
    rec['files'] += [str(out / 'sweep_layouts.md'), str(out / 'sweep_layouts.png')]
  return rec
