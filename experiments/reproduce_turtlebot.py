"""The Turtlebot reproduction end to end: pi1, pi2, a single compound policy, the
meta-policy, and the paper's table (plus activation maps, video, N sweep).

    python experiments/reproduce_turtlebot.py --out runs/repro --preset gpu
    python experiments/reproduce_turtlebot.py --out /tmp/repro --preset smoke   # CPU check

Stages (--stages): low (train pi1 on the brick course, pi2 on the dark one -- env1 /
env2, or their 48-cell versions in preset gpu, or --elementary -- and the single
policy on turtlebot-compound, same budget each), meta (train the meta-policy on
the compound course over pi1 and pi2), table (eval-table on the training layout, then
every selector on compound layouts no policy trained on, --heldout, and the N sweep).
Every stage writes into --out; `timings.json` records the wall time of each.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from experiments.stage_timings import StageTimings  # noqa: E402

PRESETS = {
    # CPU smoke test of the whole pipeline (minutes, learns little).
    'smoke': dict(elementary=('turtlebot-tiny', 'turtlebot-tiny'), compound='turtlebot-tiny-compound',
                  low_steps=20_480, meta_steps=10_240, num_envs=64, meta_envs=64,
                  episodes=64, n_steps=5, sweep=(2, 5), eval_every=10_240,
                  dqn=['burn_in=2048', 'epsilon_decay_steps=10000', 'replay_size=20480',
                       'batch_size=64', 'updates_per_iteration=1', 'target_update_period=100',
                       'iterations_per_chunk=80', 'eval_episodes=32']),
    # The same courses on a CPU (2 cores): 32x24 camera, 64 envs, wall-time capped.
    'cpu': dict(elementary=('turtlebot-env1', 'turtlebot-env2'), compound='turtlebot-compound',
                low_steps=2_000_000, meta_steps=200_000, num_envs=64, meta_envs=64,
                episodes=256, n_steps=10, sweep=(3, 10, 30), eval_every=100_000,
                env=dict(width=32, height=24),
                dqn=['burn_in=5000', 'epsilon_decay_steps=300000', 'replay_size=100000',
                     'batch_size=64', 'updates_per_iteration=1', 'target_update_period=1000',
                     'iterations_per_chunk=100', 'eval_episodes=64', 'learning_rate=0.0001',
                     'keep_checkpoints=1']),
    # The whole hierarchy on 2 CPU cores from a 64-ray LIDAR instead of the camera
    # (~3.5k env-steps/s; the pixel nets are ~100x slower to train on a CPU). The
    # layouts differ (straights vs winding), the themes are invisible to a LIDAR.
    'cpu-lidar': dict(elementary=('turtlebot-env1', 'turtlebot-env2'), compound='turtlebot-compound',
                      low_steps=1_000_000, meta_steps=100_000, num_envs=64, meta_envs=64,
                      episodes=256, n_steps=10, sweep=(3, 10, 30), eval_every=100_000,
                      meta_eval_every=25_000, env=dict(obs='lidar', lidar_rays=64),
                      dqn=['burn_in=5000', 'epsilon_decay_steps=250000', 'replay_size=200000',
                           'batch_size=64', 'updates_per_iteration=1', 'target_update_period=500',
                           'iterations_per_chunk=250', 'eval_episodes=128', 'learning_rate=0.0001',
                           'keep_checkpoints=1'],
                      meta_dqn=['updates_per_iteration=4']),
    # One H100, ~150k env-steps/s end to end (docs/RESULTS.md has the studies behind
    # these choices). pi1 and pi2 train on 48-cell versions of their courses: trained on
    # one 18-cell layout, they failed on layouts they never saw. Low-level policies use
    # 3-step targets synced every 2,000 updates, the steadiest and fastest of the CPU
    # study's four settings (1-step targets synced every 2,000 learned too slowly to
    # turn before a wall). The meta-policy gets ~5k updates in all, too few for
    # 2,000-update syncs, so it keeps 1-step targets synced every 500, with 16 updates
    # per iteration because each of its iterations costs N = 10 env steps. Rewards are
    # scaled by 0.01 in the TD targets (TD errors inside the Huber loss's quadratic
    # part): on the CPU from the LIDAR it took pi2 on env2-long from 2.3% to 75.8%
    # success in 614k env steps.
    'gpu': dict(elementary=('turtlebot-env1-long', 'turtlebot-env2-long'),
                compound='turtlebot-compound',
                low_steps=20_000_000, meta_steps=2_400_000, num_envs=2048, meta_envs=2048,
                episodes=1000, n_steps=10, sweep=(1, 3, 10, 30), eval_every=3_000_000,
                meta_eval_every=600_000,
                dqn=['burn_in=50000', 'epsilon_decay_steps=2000000', 'replay_size=1000000',
                     'batch_size=512', 'updates_per_iteration=4', 'n_step=3',
                     'target_update_period=2000', 'iterations_per_chunk=250',
                     'eval_episodes=512', 'learning_rate=0.0001', 'keep_checkpoints=1',
                     'reward_scale=0.01'],
                meta_dqn=['updates_per_iteration=16', 'n_step=1', 'target_update_period=500']),
}


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--out', required=True)
  p.add_argument('--preset', choices=sorted(PRESETS), default='smoke')
  p.add_argument('--stages', nargs='+', default=['low', 'meta', 'table'],
                 choices=['low', 'meta', 'table'])
  p.add_argument('--low-steps', type=int)
  p.add_argument('--meta-steps', type=int)
  p.add_argument('--set', action='append', default=[], help='extra DQNConfig overrides')
  p.add_argument('--meta-set', action='append', default=[], help='meta DQNConfig overrides')
  p.add_argument('--env-set', action='append', default=[], help='env overrides (low-level)')
  p.add_argument('--meta-eval-from-start', action='store_true',
                 help="the meta-policy's periodic evaluations (which keep the best checkpoint) "
                      "start at the course's start, as the table's do, not at random points")
  p.add_argument('--meta-pool', type=int, nargs='+', metavar='SEED',
                 help='train the meta-policy on these layouts of the compound course, one '
                      'drawn per episode (env option layout_pool; its periodic evaluations '
                      'too), not on layout 0; the table still plays layout 0 and --heldout')
  p.add_argument('--no-single', action='store_true', help='skip the compound-trained policy')
  p.add_argument('--low-runs', nargs='+', choices=['pi1', 'pi2', 'single'],
                 help='which low-level trainings the low stage runs (default: all); lets the '
                      'stages be split over several device calls')
  p.add_argument('--elementary', nargs=2, metavar=('ENV1', 'ENV2'),
                 help="the envs pi1 and pi2 train on (default: the preset's)")
  p.add_argument('--no-sweep', action='store_true', help='skip the N sweep of the table stage')
  p.add_argument('--n-steps', type=int, help="the meta-policy's N (low-level steps per meta-step; "
                 "the table evaluates at the N it was trained at)")
  p.add_argument('--sweep', type=int, nargs='+', metavar='N', help='the N of the N sweep')
  p.add_argument('--heldout', type=int, nargs='*', default=[1, 2, 3], metavar='SEED',
                 help='compound layouts (course_seed) no policy trained on, evaluated after '
                      'the table (default 1 2 3; none: skip)')
  p.add_argument('--no-video', action='store_true')
  p.add_argument('--minutes-per-policy', type=float, help='wall-time cap of each training')
  p.add_argument('--seed', type=int, default=0,
                 help='replicate: trainings use seeds 100 * SEED + (1, 2, 3) for pi1, pi2, '
                      'single and 100 * SEED for the meta-policy (default 0)')
  args = p.parse_args(argv)
  cfg = dict(PRESETS[args.preset])
  if args.n_steps is not None:
    if args.n_steps < 1:
      p.error(f'--n-steps must be >= 1, got {args.n_steps}')
    cfg['n_steps'] = args.n_steps
  if args.sweep:
    if min(args.sweep) < 1:
      p.error(f'--sweep takes N >= 1, got {args.sweep}')
    cfg['sweep'] = tuple(args.sweep)
  if args.elementary:
    cfg['elementary'] = tuple(args.elementary)
  low_steps = args.low_steps or cfg['low_steps']
  meta_steps = args.meta_steps or cfg['meta_steps']

  import jax
  from mjxnav import evaluation, hier, runner
  from mjxnav.cli import _parse_env_overrides
  out = os.path.abspath(args.out)
  os.makedirs(out, exist_ok=True)
  timings = StageTimings(out, str(jax.devices()[0]))
  stamp = timings.stamp
  image = cfg.get('env', {})  # observation settings (camera size, LIDAR) of every env
  env_kwargs = {'random_start_fraction': 0.9, **image, **_parse_env_overrides(args.env_set)}

  limit = 60 * args.minutes_per_policy if args.minutes_per_policy else None
  common = [f'num_envs={cfg["num_envs"]}', f'eval_every={cfg["eval_every"]}', *cfg['dqn'], *args.set]
  runs = [('pi1', cfg['elementary'][0]), ('pi2', cfg['elementary'][1])]
  if not args.no_single:
    runs.append(('single', cfg['compound']))
  if 'low' in args.stages:
    for i, (name, env) in enumerate(runs):
      if args.low_runs and name not in args.low_runs:
        continue
      t0 = time.perf_counter()
      res = runner.train(env, out_dir=os.path.join(out, name), resume=True,
                         overrides=[f'total_steps={low_steps}', f'seed={100 * args.seed + i + 1}',
                                    *common],
                         env_kwargs=env_kwargs,
                         time_limit_s=limit)
      stamp(f'train_{name}', t0, env=env, env_steps=res.env_steps, best=res.best,
            last_eval=res.last_eval, updates=res.updates)
      del res  # frees its replay buffer before the next run

  low_dirs = [os.path.join(out, 'pi1'), os.path.join(out, 'pi2')]
  meta_dir = os.path.join(out, 'meta')
  if 'meta' in args.stages:
    t0 = time.perf_counter()
    pool = {'layout_pool': tuple(args.meta_pool)} if args.meta_pool else {}
    meta = hier.build_meta_env(cfg['compound'], low_dirs, cfg['n_steps'],
                               env_kwargs={'random_start_fraction': 0.9, **image, **pool})
    eval_kwargs = {'random_start_fraction': 0.0} if args.meta_eval_from_start else {}
    eval_meta = hier.rebuild_meta_env(meta, eval_kwargs) if eval_kwargs else None
    meta.spec['eval_env_kwargs'] = eval_kwargs
    meta_eval = cfg.get('meta_eval_every', max(meta_steps // 10, cfg['meta_envs']))
    mcommon = [f'num_envs={cfg["meta_envs"]}', f'eval_every={meta_eval}',
               *cfg['dqn'], *cfg.get('meta_dqn', []), 'discount_mode=smdp', f'seed={100 * args.seed}',
               *args.meta_set]
    mcommon = [o for o in mcommon if not o.startswith(('burn_in', 'epsilon_decay_steps'))]
    mcommon = [o for o in mcommon if not o.startswith('iterations_per_chunk')]
    mcommon += [f'iterations_per_chunk={cfg.get("meta_chunk", 50)}',
                f'burn_in={min(50_000, meta_steps // 10)}',
                f'epsilon_decay_steps={meta_steps // 3}']
    res = runner.train(meta, out_dir=meta_dir, resume=True,
                       overrides=[f'total_steps={meta_steps}', *mcommon], time_limit_s=limit,
                       eval_env=eval_meta)
    with open(os.path.join(meta_dir, 'meta_env.json'), 'w') as f:
      json.dump(meta.spec, f, indent=1)
    stamp('train_meta', t0, env_steps=res.env_steps, best=res.best, last_eval=res.last_eval)

  if 'table' in args.stages:
    t0 = time.perf_counter()
    single = os.path.join(out, 'single') if not args.no_single else None
    evaluation.eval_table(cfg['compound'], low_dirs, meta_dir, os.path.join(out, 'table'),
                          single=single, episodes=cfg['episodes'], video=not args.no_video,
                          env_kwargs=image or None)
    stamp('eval_table', t0)
  if 'table' in args.stages and args.heldout:
    t0 = time.perf_counter()
    evaluation.sweep_layouts(cfg['compound'], low_dirs, meta_dir, os.path.join(out, 'table'),
                             args.heldout, single=single, episodes=min(cfg['episodes'], 512),
                             env_kwargs=image or None)
    stamp('heldout_layouts', t0)
  if 'table' in args.stages and not args.no_sweep:
    t0 = time.perf_counter()
    evaluation.sweep_n(cfg['compound'], low_dirs, meta_dir, os.path.join(out, 'table'),
                       cfg['sweep'], episodes=min(cfg['episodes'], 512), env_kwargs=image or None)
    stamp('sweep_n', t0)
  timings.finish()


if __name__ == '__main__':
  main()
