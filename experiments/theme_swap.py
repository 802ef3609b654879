"""Is it the theme or the layout? pi1 and pi2 alone on the compound course's layout
painted in one theme.

The compound course alternates brick blocks laid out as long straights with dark
blocks that wind (a turn every 1-2 cells), so at a block boundary both the look and
the turn pattern change. Painting the same layout (the same cells and walls: themes
do not enter the layout's random walk) all brick or all dark separates the two: if
pi1 still crashes where the first winding block starts when that block is brick, it
fails on the turns, not on the dark walls.

    python experiments/theme_swap.py --out runs/theme_swap --episodes 96

Writes per variant (compound, all-brick, all-dark) table.md, results.json,
episodes.npz and episode_ends.png into --out/VARIANT/, and summary.md over every
variant found there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

def one_theme(spec, theme: int, name: str):
  """`spec` with every block in `theme`: the same cells, walls where they were."""
  return dataclasses.replace(spec, name=name, blocks=tuple(
      dataclasses.replace(b, theme=theme) for b in spec.blocks))


def _inside_walls(walls, step=0.01):
  """Which points of a 1 cm grid over the course lie inside a wall box (bool)."""
  lo, hi = (walls[:, :2] - walls[:, 3:5]).min(0), (walls[:, :2] + walls[:, 3:5]).max(0)
  x, y = np.meshgrid(np.arange(lo[0], hi[0], step) + step / 2, np.arange(lo[1], hi[1], step) + step / 2)
  xy = np.stack([x.ravel(), y.ravel()], 1)
  q = np.abs(xy[:, None, :] - walls[None, :, :2]) <= walls[None, :, 3:5]
  return q.all(-1).any(-1)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--out', required=True)
  p.add_argument('--episodes', type=int, default=96)
  p.add_argument('--course-seed', type=int, default=0)
  p.add_argument('--variants', nargs='+', default=['compound', 'all-brick', 'all-dark'],
                 choices=['compound', 'all-brick', 'all-dark'])
  args = p.parse_args(argv)

  import jax
  from mjxnav import arena, demo, evaluation, hier
  low = demo.shipped_policies()
  if low is None:
    p.error('the shipped pi1 and pi2 (mjxnav/assets/turtlebot) are missing')
  from mjxnav.envs import turtlebot
  base = arena.COURSES['compound']
  # Registered for this process only, so the env's config accepts them by name.
  arena.COURSES['compound-all-brick'] = one_theme(base, 0, 'compound-all-brick')
  arena.COURSES['compound-all-dark'] = one_theme(base, 1, 'compound-all-dark')
  courses = {'compound': 'compound', 'all-brick': 'compound-all-brick',
             'all-dark': 'compound-all-dark'}
  ref = arena.Course(base, args.course_seed)
  summary = {}
  for variant in args.variants:
    course_name = courses[variant]
    course = arena.Course(arena.COURSES[course_name], args.course_seed)
    np.testing.assert_array_equal(course.cells, ref.cells)  # the same layout
    # ... and the same walls, though one theme merges more of them into one box.
    assert np.array_equal(_inside_walls(course.walls), _inside_walls(ref.walls)), variant
    kwargs = {'course': course_name, 'course_seed': args.course_seed,
              'episode_length': turtlebot.EPISODE_LENGTHS['compound']}
    meta = hier.build_meta_env('turtlebot-compound', low, 10, env_kwargs=kwargs)
    selectors = {'pi1 alone': hier.constant_selector(0), 'pi2 alone': hier.constant_selector(1)}
    t0 = time.perf_counter()
    res = hier.make_evaluator(meta, selectors, args.episodes, keep_traces=1)(jax.random.PRNGKey(0))
    wall = time.perf_counter() - t0
    out = Path(args.out) / variant
    out.mkdir(parents=True, exist_ok=True)
    reached = evaluation.reached_blocks(res, ref)  # blocks named as on the compound course
    table = hier.format_table(res, first=10) + '\n\n' + evaluation.format_reached(reached)
    (out / 'table.md').write_text(f'{variant} (turtlebot-compound layout {args.course_seed}), '
                                  f'{args.episodes} episodes, {wall:.0f} s\n\n{table}\n')
    (out / 'results.json').write_text(json.dumps(
        {'variant': variant, 'course': course_name, 'wall_s_incl_compile': wall,
         'device': str(jax.devices()[0]), 'results': {n: r.summary() for n, r in res.items()},
         'reached': reached}, indent=1))
    evaluation.write_episodes(res, out / 'episodes.npz')
    evaluation.write_episode_ends(meta.env.course, res, ['pi1', 'pi2'], out / 'episode_ends.png')
    print(f'{variant}: {wall:.0f} s\n{table}\n', flush=True)
  # Every variant in --out, this run's and earlier runs' (one variant per call works).
  for variant in courses:
    path = Path(args.out) / variant / 'results.json'
    if path.exists():
      rec = json.loads(path.read_text())
      summary[variant] = {n: {'success': r['success_rate'], 'return': r['return_mean'],
                              **rec['reached'][n]} for n, r in rec['results'].items()}
  cols = ['success', 'dark 1', 'brick 2', 'dark 2']
  lines = ['Blocks named by their place on the compound course (the theme may differ).', '',
           '| course | policy | reward | success | entered block 2 | block 3 | block 4 |',
           '|---|---|---|---|---|---|---|']
  for variant, rows in summary.items():
    for name, row in rows.items():
      lines.append(f'| {variant} | {name} | {row["return"]:.1f} | ' +
                   ' | '.join(f'{100 * row[c]:.1f}%' for c in cols) + ' |')
  (Path(args.out) / 'summary.md').write_text('\n'.join(lines) + '\n')
  print('\n'.join(lines))


if __name__ == '__main__':
  main()
