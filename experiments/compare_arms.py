"""Arms of an experiment over seeds, side by side: each run's success and reward on the
training layout and on the unseen layouts, each arm's mean, and a reference row.

A run is an `eval-table` output directory, or `TRAIN_DIR:LAYOUTS_DIR` where the training
layout and the unseen layouts were evaluated into separate directories. The training
layout's numbers come from `results.json` when it was evaluated at the N asked for,
else from the row of that N in `sweep_n.json`; the unseen layouts' from
`sweep_layouts.json`.

  python experiments/compare_arms.py --n-steps 1 \\
    --arm "without mirroring" RUN_A RUN_B RUN_C --arm "mirrored" RUN_D RUN_E RUN_F \\
    --reference "hand-crafted, by sight" SIGHT_DIR --out docs/results/X/arms_n1

writes X.md and X.png. The reference's `--reference-policy` defaults to its label.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

LEARNED = 'meta-policy (learned)'


def load_run(spec: str, policy: str, n_steps: int) -> dict:
  """{'name', 'train': (reward, success) or None, 'layouts': {course_seed: (reward, success)}}
  for one policy of one run; success as a fraction."""
  train_dir, _, layouts_dir = spec.partition(':')
  train_dir, layouts_dir = Path(train_dir), Path(layouts_dir or train_dir)
  if not train_dir.is_dir() or not layouts_dir.is_dir():
    sys.exit(f'{spec}: no such directory')
  train = None
  results = train_dir / 'results.json'
  if results.exists():
    record = json.loads(results.read_text())
    row = record['results'].get(policy)
    if row is not None and record.get('n_steps') == n_steps:
      train = (row['return_mean'], row['success_rate'])
  sweep_n = train_dir / 'sweep_n.json'
  if train is None and sweep_n.exists():
    for row in json.loads(sweep_n.read_text()):
      if row['policy'] == policy and row['n_steps'] == n_steps:
        train = (row['return_mean'], row['success_rate'])
  layouts = {}
  sweep = layouts_dir / 'sweep_layouts.json'
  if sweep.exists():
    layouts = {row['course_seed']: (row['return_mean'], row['success_rate'])
               for row in json.loads(sweep.read_text()) if row['policy'] == policy}
  if train is None and not layouts:
    sys.exit(f'{spec}: no results for {policy!r} at N = {n_steps}')
  return {'name': spec, 'train': train, 'layouts': layouts}


def columns(runs: list[dict]) -> list[str]:
  """'training layout', 'layout K' for every unseen layout any run has, and 'unseen mean'."""
  seeds = sorted({s for r in runs for s in r['layouts']})
  return ['training layout'] + [f'layout {s}' for s in seeds] + (['unseen mean'] if seeds else [])


def values(run: dict, cols: list[str]) -> dict[str, tuple[float, float] | None]:
  """(reward, success) per column; None where the run lacks it. The unseen mean needs
  every layout of the columns, so that runs are averaged over the same layouts."""
  out = {'training layout': run['train']}
  seeds = [int(c.split()[1]) for c in cols if c.startswith('layout ')]
  for s in seeds:
    out[f'layout {s}'] = run['layouts'].get(s)
  if seeds:
    have = [run['layouts'][s] for s in seeds if s in run['layouts']]
    out['unseen mean'] = tuple(np.mean(have, axis=0)) if len(have) == len(seeds) else None
  return out


def arm_mean(vals: list[dict], col: str) -> tuple[float, float] | None:
  have = [v[col] for v in vals if v[col] is not None]
  return tuple(np.mean(have, axis=0)) if have else None


def coverage(vals: list[dict], col: str) -> str:
  """' (k of n runs)' where only k of an arm's n runs have the column, so that a mean over
  fewer runs than its row names says so; '' where all have it."""
  k = sum(v[col] is not None for v in vals)
  return '' if k == len(vals) else f' ({k} of {len(vals)} runs)'


def format_markdown(arms: list[tuple[str, list[dict]]], reference: tuple[str, dict] | None,
                    n_steps: int) -> str:
  runs = [r for _, rs in arms for r in rs] + ([reference[1]] if reference else [])
  cols = columns(runs)
  cell = lambda v: '' if v is None else f'{v[0]:.1f} / {100 * v[1]:.1f}%'
  lines = [f'N = {n_steps}: reward / success, per run and as the mean over each arm\'s runs', '',
           '| run | ' + ' | '.join(cols) + ' |', '|---' * (len(cols) + 1) + '|']
  for label, rs in arms:
    vals = [values(r, cols) for r in rs]
    for r, v in zip(rs, vals):
      lines.append(f'| {label}: {r["name"]} | ' + ' | '.join(cell(v[c]) for c in cols) + ' |')
    lines.append(f'| **{label}, mean of {len(rs)}** | '
                 + ' | '.join(cell(arm_mean(vals, c)) + coverage(vals, c) for c in cols) + ' |')
  if reference:
    v = values(reference[1], cols)
    lines.append(f'| {reference[0]} | ' + ' | '.join(cell(v[c]) for c in cols) + ' |')
  return '\n'.join(lines) + '\n'


def plot(arms, reference, n_steps: int, path: str) -> str:
  from mjxnav import viz
  plt = viz._plt()
  runs = [r for _, rs in arms for r in rs] + ([reference[1]] if reference else [])
  cols = columns(runs)
  fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
  width = 0.8 / max(len(arms), 1)
  for k, (metric, ax) in enumerate(zip(('reward', 'success (%)'), axes)):
    scale = 100 if k else 1
    for a, (label, rs) in enumerate(arms):
      vals = [values(r, cols) for r in rs]
      x0 = np.arange(len(cols)) - 0.4 + width * (a + 0.5)
      means = [arm_mean(vals, c) for c in cols]
      ax.bar(x0, [scale * m[k] if m else np.nan for m in means], width * 0.9, alpha=0.35,
             color=f'C{a}', label=f'{label} (mean of {len(rs)})')
      for v in vals:   # each run as a dot: the spread over seeds is the point of the figure
        ax.plot(x0, [scale * v[c][k] if v[c] else np.nan for c in cols], 'o', color=f'C{a}',
                markersize=4)
    if reference:
      v = values(reference[1], cols)
      for i, c in enumerate(cols):
        if v[c] is not None:
          ax.hlines(scale * v[c][k], i - 0.45, i + 0.45, colors='k', linestyles='--',
                    label=reference[0] if i == 0 else None)
    ax.set_xticks(np.arange(len(cols)), cols)
    ax.set_ylabel(metric)
    if k:
      ax.set_ylim(0, 100)
  handles, labels = axes[1].get_legend_handles_labels()
  fig.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=9)
  fig.suptitle(f'evaluated at N = {n_steps}: bars are arm means, dots single runs')
  fig.tight_layout(rect=(0, 0.06, 1, 1))
  return viz.save_figure(fig, path)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--arm', nargs='+', action='append', required=True, metavar=('LABEL', 'RUN'),
                 help='a label and its runs (eval-table dirs, or TRAIN_DIR:LAYOUTS_DIR)')
  p.add_argument('--policy', default=LEARNED, help='the arms\' row in the tables')
  p.add_argument('--reference', nargs=2, metavar=('LABEL', 'RUN'))
  p.add_argument('--reference-policy', help='its row in the tables (default: its label)')
  p.add_argument('--n-steps', type=int, required=True)
  p.add_argument('--out', required=True, help='path without extension: writes OUT.md, OUT.png')
  args = p.parse_args(argv)
  for arm in args.arm:
    if len(arm) < 2:
      p.error(f'--arm {arm[0]!r} names no run')
  arms = [(a[0], [load_run(r, args.policy, args.n_steps) for r in a[1:]]) for a in args.arm]
  reference = None
  if args.reference:
    label, run = args.reference
    reference = (label, load_run(run, args.reference_policy or label, args.n_steps))
  text = format_markdown(arms, reference, args.n_steps)
  Path(args.out).parent.mkdir(parents=True, exist_ok=True)
  Path(args.out + '.md').write_text(text)
  print(text)
  print('wrote', args.out + '.md', plot(arms, reference, args.n_steps, args.out + '.png'))


if __name__ == '__main__':
  main()
