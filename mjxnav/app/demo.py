"""`mjxnav demo` / `make demo`: the hierarchy end to end on a small CPU-sized default.

1. Draws the small compound course with camera views (`course.png`).
2. Loads the shipped low-level Turtlebot policies pi1 (brick) and pi2 (dark), trained
   on a GPU (docs/RESULTS.md); without them it trains tiny ones.
3. Trains a meta-policy that sequences pi1 and pi2 on `turtlebot-tiny-compound`.
4. Evaluates the learned meta-policy, the hand-crafted switchers and each policy alone
   in one jitted sweep, and writes the table and an activation map.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax

from mjxnav import dqn
from mjxnav.app.runs import LowRun, MetaRun, TableRun, eval_table, train_low, train_meta
from mjxnav.app.tools import render_course
from mjxnav.hier import MetaSpec

ASSETS = Path(__file__).resolve().parent.parent / 'assets' / 'turtlebot'
ENV = 'turtlebot-tiny-compound'


def shipped_policies() -> list[str] | None:
  """Paths of the shipped pi1 and pi2 run directories, or None if absent."""
  dirs = [ASSETS / 'pi1', ASSETS / 'pi2']
  return [str(d) for d in dirs] if all((d / 'checkpoints').is_dir() for d in dirs) else None


N_STEPS = 5
# A step budget, not a time limit: the outcome is then the same on a slow machine as on a
# fast one.
META_STEPS = 3_072
# A smaller network than the paper's (same layout: 3 conv + 2 dense, dueling) keeps
# the CPU demo within minutes; the GPU runs use the paper-sized one.
META_CONFIG = dqn.DQNConfig(
    total_steps=META_STEPS, num_envs=32, burn_in=512, replay_size=8192, batch_size=32,
    updates_per_iteration=1, iterations_per_chunk=32, epsilon_decay_steps=4096,
    target_update_period=100, learning_rate=0.0005, eval_every=100_000, eval_episodes=16,
    discount_mode='smdp', conv_features=(16, 32, 32), hidden=128, fresh_starts=False)
TINY_LOW = dqn.DQNConfig(
    total_steps=20_480, num_envs=64, burn_in=2048, replay_size=20_480, batch_size=64,
    iterations_per_chunk=80, epsilon_decay_steps=10_000, target_update_period=100,
    eval_episodes=32)


def train_demo_meta(low: list[str], out_dir: Path, steps: int = META_STEPS, seed: int = 0,
                    progress: bool = True):
  """The demo's meta-policy over `low` on `ENV`, written to `out_dir` (with
  meta_env.json, so that eval-table can read it). Returns `dqn.train`'s result."""
  spec = MetaSpec(ENV, low=tuple(low), n_steps=N_STEPS,
                  env_kwargs={'random_start_fraction': 0.5})
  cfg = dataclasses.replace(META_CONFIG, total_steps=steps, seed=seed)
  return train_meta(MetaRun(spec, str(out_dir), cfg, resume=True), progress=progress)


def run(out_dir: str = 'runs/demo', quick: bool = False) -> dict:
  t_start = time.perf_counter()
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  print(f'mjxnav demo on {jax.devices()[0]} -> {out}/', flush=True)

  # 1. The course and what the camera sees.
  print(render_course(ENV, {}, str(out / 'course.png'), views=2, with_mujoco=False))

  # 2. Low-level policies.
  low = shipped_policies()
  if low is None:
    print('no shipped low-level policies found: training tiny ones (not the paper\'s)')
    low = []
    for i, name in enumerate(('pi1', 'pi2')):
      cfg = dataclasses.replace(TINY_LOW, seed=i + 1)
      train_low(LowRun('turtlebot-tiny', str(out / name), cfg,
                       env_kwargs={'random_start_fraction': 0.9}, resume=True))
      low.append(str(out / name))
  else:
    print(f'low-level policies: {", ".join(low)}')

  # 3. The meta-policy.
  meta_dir = out / 'meta'
  t0 = time.perf_counter()
  res = train_demo_meta(low, meta_dir, steps=1_024 if quick else META_STEPS)
  print(f'meta-policy: {res.env_steps:,} meta-steps in {time.perf_counter() - t0:.0f} s')

  # 4. The table and the activation map.
  rec = eval_table(TableRun(ENV, str(out / 'table'), meta=str(meta_dir), low=tuple(low),
                            n_steps=N_STEPS, episodes=32 if quick else 40, video=False))
  wall = time.perf_counter() - t_start
  print(f'\ndemo done in {wall:.0f} s: {out}/course.png, {out}/table/table.md, '
        f'{out}/table/activation_map.png, {out}/table/episode_ends.png')
  return {'wall_s': wall, **rec}
