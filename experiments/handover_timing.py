"""How much does the moment of the hand-over matter? The region switcher over pi1 and
pi2, deciding at every step (N = 1), handing over `d` metres before each region
boundary (`TurtlebotEnv.lookahead_selector`), for a range of d.

d = 0 is the paper's switcher deciding every step; the eval-table's look-ahead row is
d = 0.5 m at N = 10 (it decides only every 0.5 m). The best d here bounds what any
switcher that follows the true region labels can do with these two policies.

    python experiments/handover_timing.py --out runs/handover --episodes 64

Writes table.md, results.json, episodes.npz, episode_ends.png and handover.png.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--out', required=True)
  p.add_argument('--episodes', type=int, default=64)
  p.add_argument('--distances', type=float, nargs='+', default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.75])
  p.add_argument('--course-seed', type=int, default=0)
  args = p.parse_args(argv)

  import jax
  from mjxnav import demo, evaluation, hier, viz
  low = demo.shipped_policies()
  if low is None:
    p.error('the shipped pi1 and pi2 (mjxnav/assets/turtlebot) are missing')
  meta = hier.build_meta_env('turtlebot-compound', low, 1,
                             env_kwargs={'course_seed': args.course_seed})
  env = meta.env
  selectors = {f'hand over {d:.2f} m early': env.lookahead_selector([0, 1], d)
               for d in args.distances}
  t0 = time.perf_counter()
  res = hier.make_evaluator(meta, selectors, args.episodes, keep_traces=1)(jax.random.PRNGKey(0))
  wall = time.perf_counter() - t0
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  reached = evaluation.reached_blocks(res, env.course)
  table = hier.format_table(res, first=10) + '\n\n' + evaluation.format_reached(reached)
  (out / 'table.md').write_text(f'turtlebot-compound layout {args.course_seed}, N = 1, '
                                f'{args.episodes} episodes, {wall:.0f} s\n\n{table}\n')
  rows = [{'distance': d, **r.summary(), 'reached': reached[n]}
          for d, (n, r) in zip(args.distances, res.items())]
  (out / 'results.json').write_text(json.dumps(
      {'wall_s_incl_compile': wall, 'device': str(jax.devices()[0]), 'rows': rows}, indent=1))
  evaluation.write_episodes(res, out / 'episodes.npz')
  evaluation.write_episode_ends(env.course, res, ['pi1', 'pi2'], out / 'episode_ends.png')

  plt = viz._plt()
  fig, ax = plt.subplots(figsize=(6.5, 4))
  d = [r['distance'] for r in rows]
  ax.errorbar(d, [100 * r['success_rate'] for r in rows],
              yerr=[[100 * (r['success_rate'] - r['success_ci95_lo']) for r in rows],
                    [100 * (r['success_ci95_hi'] - r['success_rate']) for r in rows]],
              marker='o', capsize=3, label='reached the goal')
  for key, ls in (('dark 1', '--'), ('dark 2', ':')):
    ax.plot(d, [100 * r['reached'][key] for r in rows], ls, marker='.', label=f'entered {key}')
  ax.set_xlabel('hand-over distance before each region boundary (m)')
  ax.set_ylabel('% of episodes')
  ax.set_title(f'region switcher at N = 1, pi1 / pi2 ({args.episodes} episodes each)', fontsize=10)
  ax.legend(fontsize=8)
  viz.save_figure(fig, str(out / 'handover.png'))
  print(f'{wall:.0f} s\n{table}')


if __name__ == '__main__':
  main()
