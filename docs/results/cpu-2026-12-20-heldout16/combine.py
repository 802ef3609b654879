"""One layout table over several `sweep_layouts` runs of the same policies, episodes and
seed on different layouts (here layouts 1-8 and 9-16, run before layouts/ kept each
layout's episodes).

The pooled paired differences are rebuilt from each layout's own (`paired_learned_minus`:
mean, normal 95% half-width of n episodes, discordant counts), which fix each layout's
sum and sum of squares of the per-episode differences, so the pooled figures are those
of `hier.paired_difference` over all the episodes (checked: one run alone gives back its
sweep_layouts_paired.json to the last digit).

    python docs/results/cpu-2026-12-20-heldout16/combine.py OUT RUN_DIR [RUN_DIR ...]
"""

import json
import sys
from pathlib import Path

import numpy as np

from mjxnav import evaluation


def pooled_from_layouts(diffs: list[dict]) -> dict:
  n = np.array([d['episodes'] for d in diffs], float)
  out = {'episodes': int(n.sum())}
  for what in ('return', 'success'):
    m = np.array([d[f'{what}_diff'] for d in diffs])
    sd = np.array([d[f'{what}_diff_ci95'] for d in diffs]) * np.sqrt(n) / 1.96
    total, squares = (n * m).sum(), ((n - 1) * sd ** 2 + n * m ** 2).sum()
    mean = total / n.sum()
    var = (squares - n.sum() * mean ** 2) / (n.sum() - 1)
    out[f'{what}_diff'] = float(mean)
    out[f'{what}_diff_ci95'] = float(1.96 * np.sqrt(max(var, 0.0) / n.sum()))
  out['only_a'] = int(sum(d['only_a'] for d in diffs))
  out['only_b'] = int(sum(d['only_b'] for d in diffs))
  return out


def main(out_dir, *run_dirs):
  # A layout evaluated by two runs (run from both ends of the list) counts once.
  rows = list({(r['course_seed'], r['policy']): r for d in run_dirs
               for r in json.loads((Path(d) / 'sweep_layouts.json').read_text())}.values())
  rows.sort(key=lambda r: r['course_seed'])
  seeds = [r['course_seed'] for r in rows]
  episodes = {r['episodes'] for r in rows}
  assert len(episodes) == 1, episodes
  names = [n for n in dict.fromkeys(r['policy'] for r in rows) if n != evaluation.LEARNED]
  pooled = {n: pooled_from_layouts([r['paired_learned_minus'] for r in rows if r['policy'] == n])
            for n in names}
  across = {n: evaluation.across_layouts(rows, n) for n in names}
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  env = 'turtlebot-compound'
  md = (evaluation.format_layout_table(rows, env, episodes.pop()) + '\n\n' +
        evaluation.format_layout_paired(rows, pooled, across) + '\n')
  (out / 'sweep_layouts.md').write_text(md)
  (out / 'sweep_layouts.json').write_text(json.dumps(rows, indent=1))
  (out / 'sweep_layouts_paired.json').write_text(json.dumps(
      {'reference': evaluation.LEARNED, 'course_seeds': sorted(set(seeds)), 'pooled': pooled,
       'across_layouts': across}, indent=1))
  evaluation._plot_layouts(rows, env, rows[0]['episodes'], out / 'sweep_layouts.png', pooled)
  print(md)


if __name__ == '__main__':
  main(*sys.argv[1:])
