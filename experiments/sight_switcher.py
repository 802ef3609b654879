"""A hand-crafted switcher that looks, instead of reading the region label
(`TurtlebotEnv.sight_selector`): pi2 while the bottom of the frame (the floor just
ahead, or a wall the robot faces) shows the dark theme, else pi1. This sweeps its one
parameter, the share of dark-theme pixels above which pi2 drives, at a given N.

The region switchers (`hier.region_selector`, `TurtlebotEnv.lookahead_selector`) hand
over at a fixed distance from each boundary, and experiments/handover_timing.py found
no one distance that suits every boundary. The floor at the bottom of the frame lies a
fixed distance ahead too, but how much of it shows the new theme also depends on how
the robot is turned towards the next block's opening.

    python experiments/sight_switcher.py --out runs/sight --episodes 64

Writes results.json and, per layout, layout{k}/table.md, episodes.npz and
episode_ends.png.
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
  p.add_argument('--n-steps', type=int, default=1)
  p.add_argument('--rows', type=int, default=None, help='bottom rows read (default a sixth)')
  p.add_argument('--thresholds', type=float, nargs='+', default=[0.1, 0.3, 0.5, 0.7, 0.9])
  p.add_argument('--course-seed', type=int, nargs='+', default=[0],
                 help='layouts of turtlebot-compound (0 is the one every policy trained on)')
  p.add_argument('--seed', type=int, default=0, help='episode keys (a threshold picked on '
                 'one seed is checked on another)')
  args = p.parse_args(argv)

  import jax
  from mjxnav import demo, evaluation, hier
  low = demo.shipped_policies()
  if low is None:
    p.error('the shipped pi1 and pi2 (mjxnav/assets/turtlebot) are missing')
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  rows = []
  for cs in evaluation.check_course_seeds(args.course_seed):
    # A layout is the model itself, so each compiles its own sweep.
    meta = hier.build_meta_env('turtlebot-compound', low, args.n_steps,
                               env_kwargs={'course_seed': cs})
    selectors = {f'pi2 above {t:.2f} dark': meta.env.sight_selector([0, 1], t, args.rows)
                 for t in args.thresholds}
    t0 = time.perf_counter()
    res = hier.make_evaluator(meta, selectors, args.episodes, keep_traces=1)(
        jax.random.PRNGKey(args.seed))
    wall = time.perf_counter() - t0
    reached = evaluation.reached_blocks(res, meta.env.course)
    table = hier.format_table(res, first=10) + '\n\n' + evaluation.format_reached(reached)
    sub = out / f'layout{cs}'
    sub.mkdir(exist_ok=True)
    (sub / 'table.md').write_text(
        f'turtlebot-compound layout {cs}, N = {args.n_steps}, bottom {args.rows or "sixth of the"} rows, '
        f'{args.episodes} episodes from key {args.seed}, {wall:.0f} s\n\n{table}\n')
    evaluation.write_episodes(res, sub / 'episodes.npz')
    evaluation.write_episode_ends(meta.env.course, res, ['pi1', 'pi2'], sub / 'episode_ends.png')
    rows += [{'course_seed': cs, 'threshold': t, 'wall_s_incl_compile': wall, **r.summary(),
              'reached': reached[n]} for t, (n, r) in zip(args.thresholds, res.items())]
    print(f'layout {cs}, {wall:.0f} s\n{table}', flush=True)
  (out / 'results.json').write_text(json.dumps(
      {'device': str(jax.devices()[0]), 'n_steps': args.n_steps, 'rows_used': args.rows,
       'episodes': args.episodes, 'key': args.seed, 'rows': rows}, indent=1))


if __name__ == '__main__':
  main()
