"""`mjxnav demo` / `make demo`: the hierarchy end to end on a small CPU-sized default.

1. Draws the small compound course with camera views (`course.png`).
2. Loads the shipped low-level Turtlebot policies pi1 (brick course) and pi2 (dark
   course), trained on a GPU (see docs/RESULTS.md); without them it trains tiny ones.
3. Trains a meta-policy that sequences pi1 and pi2 on `turtlebot-tiny-compound`.
4. Evaluates the learned meta-policy, the hand-crafted switcher and each policy alone
   in one jitted sweep, and writes the table and an activation map.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

ASSETS = Path(__file__).parent / 'assets' / 'turtlebot'
ENV = 'turtlebot-tiny-compound'


def shipped_policies() -> list[str] | None:
  """Paths of the shipped pi1 and pi2 run directories, or None if absent."""
  dirs = [ASSETS / 'pi1', ASSETS / 'pi2']
  return [str(d) for d in dirs] if all((d / 'checkpoints').is_dir() for d in dirs) else None


N_STEPS = 5
# A step budget, not a time limit: the outcome is then the same on a slow machine as on a
# fast one (a 45 s limit gave 3,072 meta-steps and ~50% success on an idle 2-core
# machine, 2,048 steps and 0% on a busy one). Training seeds 0-4 at 3,072 gave 45-67.5%
# (experiments/demo_seeds.py).
META_STEPS = 3_072


def train_meta(low: list[str], out_dir: Path, steps: int = META_STEPS, seed: int = 0,
               resume: bool = True, progress: bool = True):
  """The demo's meta-policy over `low` on `ENV`, written to `out_dir` (with
  meta_env.json, so that eval-table can read it). Returns `runner.train`'s result."""
  import json
  from mjxnav import hier, runner
  meta = hier.build_meta_env(ENV, low, N_STEPS, env_kwargs={'random_start_fraction': 0.5})
  # A smaller network than the paper's (same layout: 3 conv + 2 dense, dueling) keeps
  # the CPU demo within minutes; the GPU runs use the paper-sized one.
  res = runner.train(meta, out_dir=out_dir, resume=resume, progress=progress,
                     overrides=[f'total_steps={steps}', 'num_envs=32', 'burn_in=512',
                                'replay_size=8192', 'batch_size=32',
                                'updates_per_iteration=1', 'iterations_per_chunk=32',
                                'epsilon_decay_steps=4096', 'target_update_period=100',
                                'learning_rate=0.0005', 'eval_every=100000',
                                'eval_episodes=16', 'discount_mode=smdp',
                                'conv_features=16,32,32', 'hidden=128', f'seed={seed}'])
  (Path(out_dir) / 'meta_env.json').write_text(json.dumps(meta.spec, indent=1))
  return res


def run(out_dir: str = 'runs/demo', quick: bool = False) -> dict:
  import jax
  from mjxnav import cli, evaluation, runner
  t_start = time.perf_counter()
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  print(f'mjxnav demo on {jax.devices()[0]} -> {out}/', flush=True)

  # 1. The course and what the camera sees.
  cli.main(['render', '--env', ENV, '--out', str(out / 'course.png'), '--views', '2',
            '--no-mujoco'])

  # 2. Low-level policies.
  low = shipped_policies()
  if low is None:
    print('no shipped low-level policies found: training tiny ones (not the paper\'s)')
    low = []
    for name, env in (('pi1', 'turtlebot-tiny'), ('pi2', 'turtlebot-tiny')):
      d = out / name
      runner.train(env, out_dir=d, resume=True, env_kwargs={'random_start_fraction': 0.9},
                   overrides=['total_steps=20480', 'num_envs=64', 'burn_in=2048',
                              'replay_size=20480', 'batch_size=64', 'iterations_per_chunk=80',
                              'epsilon_decay_steps=10000', 'target_update_period=100',
                              'eval_episodes=32', f'seed={len(low) + 1}'])
      low.append(str(d))
  else:
    print(f'low-level policies: {", ".join(low)}')

  # 3. The meta-policy.
  meta_dir = out / 'meta'
  t0 = time.perf_counter()
  res = train_meta(low, meta_dir, steps=1_024 if quick else META_STEPS)
  print(f'meta-policy: {res.env_steps:,} meta-steps in {time.perf_counter() - t0:.0f} s')

  # 4. The table and the activation map (6 selectors x 40 episodes: the sweep's cost
  # grows with their product, and the demo must stay within 5 minutes on 2 cores).
  rec = evaluation.eval_table(ENV, low, str(meta_dir), str(out / 'table'), n_steps=N_STEPS,
                              episodes=32 if quick else 40, video=False)
  wall = time.perf_counter() - t_start
  print(f'\ndemo done in {wall:.0f} s: {out}/course.png, {out}/table/table.md, '
        f'{out}/table/activation_map.png, {out}/table/episode_ends.png')
  return {'wall_s': wall, **rec}
