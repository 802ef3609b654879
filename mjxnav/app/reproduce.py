"""`mjxnav reproduce`: the whole Turtlebot table in one resumable command.

Stages, in order, each into its own directory of OUT:
  pi1         the brick behaviour, trained across TRAIN layouts of the brick courses
  pi2         the dark behaviour, likewise on the dark courses
  elementary  pi1 / pi2 alone on HELDOUT layouts (no policy trained or selected on
              them) of their own elementary courses and of the compound course painted
              in their own theme (`elementary/`)
  single      one policy trained across TRAIN layouts of the compound course (same budget)
  meta        the meta-policy sequencing pi1 and pi2 (`Preset.meta_low`: or pi1, pi2 and
              the single policy) across TRAIN compound layouts, at N
  table       on HELDOUT compound layouts: every row of the paper's table
              (`table/sweep_layouts.md`, the layouts as the samples of the paired
              intervals), and the N sweep beside it (`table/sweep_n*`)
Training evaluations pick each policy's best checkpoint on VAL layouts, from the start.
A training stage ends at its step budget or its time budget (`Preset.stage_minutes`),
whichever comes first.

`OUT/stages.json` records each finished stage (wall time, env steps, best evaluation):
run again, finished stages are skipped, a stage in progress resumes from its last
checkpoint (`dqn.train`'s exact resume), an evaluation reads back what it evaluated.
`OUT/protocol.json` holds the layout sets (`presets.Preset.protocol`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Sequence

import jax

from mjxnav import evaluation
from mjxnav.app import presets
from mjxnav.app.runs import LowRun, MetaRun, TableRun, eval_table, train_low, train_meta
from mjxnav.config import apply_overrides
from mjxnav.errors import ConfigError
from mjxnav.hier import MetaSpec

STAGES = ('pi1', 'pi2', 'elementary', 'single', 'meta', 'table')


class _Stages:
  """OUT/stages.json: what finished, and how long it took."""

  def __init__(self, out: Path):
    self.path = out / 'stages.json'
    self.done = json.loads(self.path.read_text()) if self.path.exists() else {}

  def finish(self, stage: str, wall_s: float, **info) -> None:
    self.done[stage] = {'wall_s': round(wall_s, 1), 'device': str(jax.devices()[0]), **info}
    tmp = self.path.with_suffix('.tmp')
    tmp.write_text(json.dumps(self.done, indent=1))
    tmp.replace(self.path)


def _pool(preset: presets.Preset, seeds) -> dict:
  return {**dict(preset.env_kwargs), 'layout_pool': tuple(seeds)}


def low_run(preset: presets.Preset, stage: str, out: Path, time_limit_min=None) -> LowRun:
  """The training run of stage 'pi1', 'pi2' or 'single'."""
  env = {'pi1': preset.pi1_env, 'pi2': preset.pi2_env, 'single': preset.compound_env}[stage]
  seed = 1 + ('pi1', 'pi2', 'single').index(stage)
  cfg = dataclasses.replace(preset.low, total_steps=preset.low_steps, seed=seed)
  return LowRun(env, str(out / stage), cfg,
                env_kwargs={**_pool(preset, preset.train_seeds), 'random_start_fraction': 1.0},
                eval_env_kwargs={'layout_pool': tuple(preset.val_seeds),
                                 'random_start_fraction': 0.0},
                resume=True, time_limit_min=time_limit_min)


def meta_run(preset: presets.Preset, out: Path, time_limit_min=None) -> MetaRun:
  """The training run of stage 'meta' (over the runs of `preset.meta_low` in `out`:
  meta action i runs the i-th; the single policy is named 'compound', as in the tables)."""
  spec = MetaSpec(preset.compound_env, low=tuple(str(out / s) for s in preset.meta_low),
                  names=tuple('compound' if s == 'single' else s for s in preset.meta_low),
                  n_steps=preset.n_steps,
                  env_kwargs={**_pool(preset, preset.train_seeds), 'random_start_fraction': 1.0},
                  eval_env_kwargs={'layout_pool': tuple(preset.val_seeds),
                                   'random_start_fraction': 0.0})
  cfg = dataclasses.replace(preset.meta, total_steps=preset.meta_steps, seed=0)
  return MetaRun(spec, str(out / 'meta'), cfg, resume=True, time_limit_min=time_limit_min)


def compound_table(preset: presets.Preset, out: Path) -> TableRun:
  """Stage 'table' on the compound course: every row on HELDOUT layouts, the N sweep."""
  return TableRun(
      preset.compound_env, str(out / 'table'), meta=str(out / 'meta'), single=str(out / 'single'),
      n_steps=preset.n_steps, episodes=preset.episodes, env_kwargs=dict(preset.env_kwargs),
      course_seeds=preset.heldout_seeds, sweep_n=preset.sweep_n,
      sweep_episodes=preset.episodes, n_sweep_episodes=preset.n_sweep_episodes,
      layout_batch=preset.layout_batch, video=False)


def elementary_envs(preset: presets.Preset, policy: str) -> list[str]:
  """Where stage 'table' plays pi1 / pi2 alone on HELDOUT layouts: its elementary
  course and the compound course in its own theme (the one it trained on)."""
  i = ('pi1', 'pi2').index(policy)
  return list(dict.fromkeys((preset.elementary_envs[i], (preset.pi1_env, preset.pi2_env)[i])))


def run(out_dir: str, preset: str | presets.Preset = 'tiny', stages=None,
        time_limit_min: float | None = None, stage_minutes: float | None = None,
        learner: str | None = None, meta_low: Sequence[str] | None = None,
        low_overrides: Sequence[str] = (), meta_overrides: Sequence[str] = (),
        log: Callable[[str], None] = print,
        progress: bool = True) -> dict:
  """Runs (or resumes) the reproduction into `out_dir`; returns stages.json's record.

  `stages`: only these (default all, in order). `time_limit_min`: stop cleanly (the
  stage in progress saves) once this much wall time has passed; run again to go on.
  `stage_minutes`: each training stage's time budget in place of the preset's (longer
  training; the step budgets still apply). `learner`: 'dqn' or 'pqn' for every stage in
  place of the preset's (`presets.with_learner`; compare them in separate `out_dir`s).
  `meta_low`: the stages the meta-policy sequences in place of the preset's
  (`Preset.meta_low`, e.g. pi1 pi2 single).
  `low_overrides` / `meta_overrides`: `key=value` changes to the learner settings of
  pi1, pi2 and the single policy / of the meta-policy (`config.apply_overrides`). A
  stage resumed with other settings than it began with raises (`dqn.train`).
  """
  preset = presets.PRESETS[preset] if isinstance(preset, str) else preset
  if learner is not None:
    preset = presets.with_learner(preset, learner)
  if stage_minutes is not None:
    preset = dataclasses.replace(preset, stage_minutes=stage_minutes)
  if meta_low is not None:
    preset = dataclasses.replace(preset, meta_low=tuple(meta_low))
  preset = dataclasses.replace(preset, low=apply_overrides(preset.low, low_overrides),
                               meta=apply_overrides(preset.meta, meta_overrides))
  stages = list(stages or STAGES)
  bad = [s for s in stages if s not in STAGES]
  if bad:
    raise ConfigError(f'unknown stages {", ".join(bad)}; the stages are {", ".join(STAGES)}')
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  (out / 'protocol.json').write_text(json.dumps(preset.protocol(), indent=1))
  record = _Stages(out)
  started = time.perf_counter()

  def budget() -> tuple[float | None, bool]:
    """A training stage's time limit (minutes), and whether it is the stage's own."""
    left = (None if time_limit_min is None
            else max(time_limit_min - (time.perf_counter() - started) / 60, 1e-3))
    own = preset.stage_minutes
    if own is not None and (left is None or own <= left):
      return own, True
    return left, False

  for i, stage in enumerate(s for s in STAGES if s in stages):
    if stage in record.done:
      log(f'[{i + 1}/{len(stages)}] {stage}: done before ({record.done[stage]["wall_s"]:.0f} s)')
      continue
    log(f'[{i + 1}/{len(stages)}] {stage} ...')
    t0 = time.perf_counter()
    if stage == 'table':
      info = _table(preset, out, log)
    elif stage == 'elementary':
      info = _elementary(preset, out, log)
    else:
      limit, own = budget()
      res = (train_meta(meta_run(preset, out, limit), progress=progress, log=log)
             if stage == 'meta' else
             train_low(low_run(preset, stage, out, limit), progress=progress, log=log))
      algorithm = (preset.meta if stage == 'meta' else preset.low).algorithm
      overrides = meta_overrides if stage == 'meta' else low_overrides
      info = {'env_steps': res.env_steps, 'best': res.best, 'learner': algorithm,
              'overrides': list(overrides),
              **({'low': list(preset.meta_low)} if stage == 'meta' else {}),
              'time_budget_min': limit, 'time_budget_reached': res.interrupted}
      if res.signalled:  # not finished, whatever its budget: the same command goes on
        log(f'{stage}: stopped at {res.env_steps:,} steps; run again to go on')
        raise KeyboardInterrupt
      if res.interrupted and not own:
        log(f'{stage}: stopped at {res.env_steps:,} steps; run again to go on')
        return record.done
    wall = time.perf_counter() - t0
    record.finish(stage, wall, **info)
    log(f'[{i + 1}/{len(stages)}] {stage}: {wall:.0f} s')
  _summary(record.done, log)
  return record.done


def _table(preset: presets.Preset, out: Path, log) -> dict:
  log('  table: compound course, held-out layouts')
  files = eval_table(compound_table(preset, out))['files']
  return {'files': files, 'heldout_seeds': list(preset.heldout_seeds)}


def _elementary(preset: presets.Preset, out: Path, log) -> dict:
  files = []
  image = dict(preset.env_kwargs)
  for name in ('pi1', 'pi2'):
    for env in elementary_envs(preset, name):
      log(f'  table: {name} alone on {env}, held-out layouts')
      where = out / 'elementary' / f'{name}-{env}'
      evaluation.sweep_layouts(env, [str(out / name)], None, str(where), preset.heldout_seeds,
                               episodes=preset.episodes, env_kwargs=image,
                               layout_batch=preset.layout_batch, names=[name])
      files.append(str(where / 'sweep_layouts.md'))
  return {'files': files, 'heldout_seeds': list(preset.heldout_seeds)}


def _summary(done: dict, log) -> None:
  total = sum(v['wall_s'] for v in done.values())
  log('stage times: ' + ', '.join(f'{k} {v["wall_s"]:.0f} s' for k, v in done.items()) +
      f'; {total / 60:.1f} min in all')
