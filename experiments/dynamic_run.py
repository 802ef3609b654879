"""The dynamic-obstacle task end to end: the meta-policy over 'drive' and 'yield' from the
LIDAR, then the table (learned vs hand-crafted vs each behaviour alone) and the video.

    python experiments/dynamic_run.py --out runs/dynamic --preset gpu        # one GPU
    python experiments/dynamic_run.py --out runs/dynamic --preset cpu        # 2 CPU cores, ~25 min
    python experiments/dynamic_run.py --out /tmp/dynamic --preset smoke      # CPU check

Stages (--stages): meta (train the meta DQN on turtlebot-dynamic: obs = 2 stacked
360-ray scans, vector torso; the low-level behaviours are the env's scripted 'drive'
and 'yield', see mjxnav/envs/dynamic.py), table (`mjxnav eval-table`: --episodes per
selector from the start cell, table.md, results.json, activation_map.png, episode
video with the LIDAR scan beside the top-down view). Everything goes under --out:

    OUT/meta/            the meta-policy's run directory (+ meta_env.json)
    OUT/table/           table.md, results.json, activation_map.png, episode.mp4 (.gif)
    OUT/timings.json     wall time of each stage, device, env steps

The same as the CLI:
    mjxnav train-meta --env turtlebot-dynamic --low drive yield --n-steps 2 --out OUT/meta \\
        --env-set random_start_fraction=0.5 --steps ... --num-envs ...
    mjxnav eval-table --env turtlebot-dynamic --meta OUT/meta --episodes 1000 --out OUT/table
"""

from __future__ import annotations

from mjxnav import dqn
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments.stage_timings import StageTimings  # noqa: E402

ENV = 'turtlebot-dynamic'
LOW = ('drive', 'yield')
PRESETS = {
    # CPU smoke test of the whole pipeline (a few minutes on 2 cores; learns little).
    'smoke': dict(meta_steps=8_192, num_envs=64, episodes=32, n_steps=2, minutes=10.0,
                  dqn=['burn_in=1024', 'replay_size=16384', 'batch_size=64',
                       'updates_per_iteration=1', 'iterations_per_chunk=32',
                       'target_update_period=100', 'learning_rate=0.0005',
                       'epsilon_decay_steps=4096', 'eval_every=8192', 'eval_episodes=16']),
    # 2 CPU cores, ~15 minutes of training (LIDAR obs and scripted behaviours: no camera,
    # no low-level networks, so a CPU trains the meta-policy for real).
    'cpu': dict(meta_steps=150_000, num_envs=64, episodes=128, n_steps=2, minutes=15.0,
                dqn=['burn_in=2048', 'replay_size=100000', 'batch_size=64',
                     'updates_per_iteration=1', 'iterations_per_chunk=50',
                     'target_update_period=500', 'learning_rate=0.0003',
                     'epsilon_decay_steps=40000', 'eval_every=25000', 'eval_episodes=32']),
    # One H100 (a few minutes of training; --minutes caps it).
    'gpu': dict(meta_steps=5_000_000, num_envs=2048, episodes=1000, n_steps=2, minutes=4.0,
                dqn=['burn_in=50000', 'replay_size=1000000', 'batch_size=512',
                     'updates_per_iteration=4', 'iterations_per_chunk=100',
                     'target_update_period=500', 'learning_rate=0.0001',
                     'epsilon_decay_steps=1000000', 'eval_every=500000',
                     'eval_episodes=512', 'keep_checkpoints=1']),
}


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--out', required=True)
  p.add_argument('--preset', choices=sorted(PRESETS), default='smoke')
  p.add_argument('--stages', nargs='+', default=['meta', 'table'], choices=['meta', 'table'])
  p.add_argument('--meta-steps', type=int, help='meta-steps (summed over envs)')
  p.add_argument('--n-steps', type=int, help='N, low-level steps per meta-step')
  p.add_argument('--episodes', type=int, help='eval-table episodes per selector')
  p.add_argument('--minutes', type=float, help='wall-time cap of the training')
  p.add_argument('--set', action='append', default=[], help='extra DQNConfig overrides')
  p.add_argument('--env-set', action='append', default=[], help='env overrides (both stages)')
  p.add_argument('--train-start-fraction', type=float, default=0.5,
                 help='random_start_fraction while training (evaluation starts at cell 0)')
  p.add_argument('--no-video', action='store_true')
  args = p.parse_args(argv)
  cfg = dict(PRESETS[args.preset])
  meta_steps = args.meta_steps or cfg['meta_steps']
  n_steps = args.n_steps or cfg['n_steps']
  episodes = args.episodes or cfg['episodes']
  minutes = args.minutes if args.minutes is not None else cfg['minutes']

  import jax
  from mjxnav import evaluation, hier, runner
  from mjxnav.cli import _parse_env_overrides
  out = os.path.abspath(args.out)
  os.makedirs(out, exist_ok=True)
  timings = StageTimings(out, str(jax.devices()[0]))
  stamp = timings.stamp
  env_kwargs = _parse_env_overrides(args.env_set)

  meta_dir = os.path.join(out, 'meta')
  if 'meta' in args.stages:
    t0 = time.perf_counter()
    train_kwargs = {'random_start_fraction': args.train_start_fraction, **env_kwargs}
    meta = evaluation.build_meta_env(ENV, list(LOW), n_steps, env_kwargs=train_kwargs)
    res = dqn.train(meta, out_dir=meta_dir, resume=True, time_limit_s=60 * minutes,
                       overrides=[f'total_steps={meta_steps}', f'num_envs={cfg["num_envs"]}',
                                  'discount_mode=smdp', *cfg['dqn'], *args.set])
    with open(os.path.join(meta_dir, 'meta_env.json'), 'w') as f:
      json.dump(meta.spec, f, indent=1)
    stamp('train_meta', t0, env_steps=res.env_steps, low_level_steps_approx=res.env_steps * n_steps,
          updates=res.updates, best=res.best, last_eval=res.last_eval,
          interrupted=res.interrupted)
    del res

  if 'table' in args.stages:
    t0 = time.perf_counter()
    rec = evaluation.eval_table(ENV, list(LOW), meta_dir, os.path.join(out, 'table'),
                                n_steps=n_steps, episodes=episodes, env_kwargs=env_kwargs,
                                video=not args.no_video)
    stamp('eval_table', t0, eval_wall_s_incl_compile=rec['wall_s_incl_compile'],
          results={k: {m: v[m] for m in ('success_rate', 'return_mean', 'return_ci95')}
                   for k, v in rec['results'].items()})
  timings.finish()


if __name__ == '__main__':
  main()
