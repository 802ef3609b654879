"""Replicates of the Turtlebot reproduction side by side: the table and the held-out
layouts of each run, their mean and spread over runs, and a plot.

Each run directory is one `reproduce_turtlebot.py --seed K` output (or a copy of its
`table/` folder's parent): it holds `table/results.json` (the 1,000-episode table on
the layout the policies trained on) and, if the held-out layouts were evaluated,
`table/sweep_layouts.json`. Where the tables record which blocks of the course the
episodes entered (`reached`), seeds.md also gives their mean over runs.

  python experiments/summarize_seeds.py runs/repro_s runs/seed1 runs/seed2 --out docs/results/X

writes seeds.md, seeds.json and seeds.png into --out.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def load_run(run_dir: str) -> dict:
  """{'name', 'train': {policy: (reward, success)}, 'heldout': {policy: (reward, success)}}:
  success as a fraction; held-out values are means over the run's held-out layouts."""
  table = Path(run_dir) / 'table'
  path = table / 'results.json'
  if not path.exists():
    sys.exit(f'{run_dir}: no table/results.json (run the table stage first)')
  record = json.loads(path.read_text())
  res = record['results']
  out = {'name': str(run_dir), 'train': {p: (r['return_mean'], r['success_rate']) for p, r in res.items()},
         'heldout': {}, 'reached': record.get('reached', {})}
  layouts = table / 'sweep_layouts.json'
  if layouts.exists():
    rows = json.loads(layouts.read_text())
    for p in dict.fromkeys(r['policy'] for r in rows):
      mine = [r for r in rows if r['policy'] == p]
      out['heldout'][p] = (float(np.mean([r['return_mean'] for r in mine])),
                           float(np.mean([r['success_rate'] for r in mine])))
  return out


def summarize(runs: list[dict]) -> dict:
  """Per policy and course set ('train', 'heldout'): the per-run values (None where a
  run lacks the policy), the mean and sample standard deviation over the runs that
  have it (sd nan for one run), and how many runs had it."""
  summary = {}
  for where in ('train', 'heldout'):
    # The order of the run with the most policies (a later run may add a baseline).
    order = sorted(runs, key=lambda r: -len(r[where]))
    policies = list(dict.fromkeys(p for r in order for p in r[where]))
    summary[where] = {}
    for p in policies:
      per_run = [r[where].get(p) for r in runs]  # None where a run lacks the policy
      vals = np.array([v for v in per_run if v is not None], np.float64)
      sd = vals.std(0, ddof=1) if len(vals) > 1 else np.full(2, np.nan)
      summary[where][p] = {'runs': len(vals),
                           'reward': [None if v is None else v[0] for v in per_run],
                           'success': [None if v is None else v[1] for v in per_run],
                           'reward_mean': float(vals[:, 0].mean()), 'reward_sd': float(sd[0]),
                           'success_mean': float(vals[:, 1].mean()), 'success_sd': float(sd[1])}
  return summary


def summarize_reached(runs: list[dict]) -> dict:
  """Per policy, the mean over the runs whose table has it of the share of episodes
  that entered each block of the training layout (`eval-table`'s `reached`)."""
  policies = list(dict.fromkeys(p for r in runs for p in r.get('reached', {})))
  out = {}
  for p in policies:
    rows = [r['reached'][p] for r in runs if p in r.get('reached', {})]
    other = next((row for row in rows if list(row) != list(rows[0])), None)
    if other is not None:
      sys.exit(f'the runs\' courses have different blocks ({", ".join(rows[0])} against '
               f'{", ".join(other)}): replicates must share a course')
    out[p] = {block: float(np.mean([row[block] for row in rows])) for block in rows[0]}
  return out


def format_markdown(summary: dict, names: list[str]) -> str:
  lines = []
  titles = {'train': 'the layout the policies trained on',
            'heldout': 'the held-out layouts (the mean over the layouts)'}
  for where, rows in summary.items():
    if not rows:
      continue
    lines += [f'On {titles[where]}: reward / success per run, then mean ± sd over runs', '',
              '| policy | ' + ' | '.join(names) + ' | mean reward | mean success |',
              '|---|' + '---|' * (len(names) + 2)]
    for p, s in rows.items():
      cells = ['–' if r is None else f'{r:.1f} / {100 * v:.1f}%'
               for r, v in zip(s['reward'], s['success'])]
      lines.append(f'| {p} | ' + ' | '.join(cells) +
                   f' | {s["reward_mean"]:.1f} ± {s["reward_sd"]:.1f} | '
                   f'{100 * s["success_mean"]:.1f}% ± {100 * s["success_sd"]:.1f} |')
    lines.append('')
  return '\n'.join(lines)


def plot(summary: dict, path: str):
  from mjxnav import viz
  plt = viz._plt()
  wheres = [w for w in ('train', 'heldout') if summary[w]]
  fig, axes = plt.subplots(len(wheres), 2, figsize=(11, 4.2 * len(wheres)), squeeze=False)
  axes = axes.ravel()
  label = {'train': 'training layout', 'heldout': 'held-out layouts (mean)'}
  for k, where in enumerate(wheres):
    rows = summary[where]
    names = list(rows)
    for j, (key, scale, unit) in enumerate((('success', 100, 'success (%)'),
                                           ('reward', 1, 'average cumulative reward'))):
      ax = axes[2 * k + j]
      x = np.arange(len(names))
      ax.bar(x, [scale * rows[n][f'{key}_mean'] for n in names], 0.6, color='0.8')
      for i, n in enumerate(names):  # each run as a dot over its mean's bar
        vals = scale * np.asarray([v for v in rows[n][key] if v is not None])
        ax.plot(np.full(len(vals), i) + np.linspace(-0.15, 0.15, len(vals)), vals, 'o', ms=4, color='C0')
      ax.set_xticks(x, [n.replace(' meta-policy', '').replace(', one meta-step', ',\n') for n in names],
                    rotation=35, ha='right', fontsize=8)
      ax.set_ylabel(unit)
      ax.set_title(label[where], fontsize=10)
  fig.suptitle('replicates: mean (bars) and each run (dots)')
  fig.tight_layout()
  return viz.save_figure(fig, path)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('runs', nargs='+', help='run directories, one per replicate')
  p.add_argument('--labels', nargs='+', help='a column name per run (default: the folder names)')
  p.add_argument('--out', required=True)
  args = p.parse_args(argv)
  runs = [load_run(r) for r in args.runs]
  summary = summarize(runs)
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  names = args.labels or [Path(r['name']).name for r in runs]
  if len(names) != len(runs):
    sys.exit(f'{len(names)} labels for {len(runs)} runs')
  text = format_markdown(summary, names)
  reached = summarize_reached(runs)
  if reached:  # tables written since eval-table records where episodes end
    from mjxnav import evaluation
    have = sum(bool(r['reached']) for r in runs)
    text += (f'\nOn the training layout, the mean over the {have} runs that record it:\n\n'
             + evaluation.format_reached(reached) + '\n')
  (out / 'seeds.md').write_text(text)
  (out / 'seeds.json').write_text(json.dumps({'runs': names, **summary, 'reached': reached}, indent=1))
  plot(summary, str(out / 'seeds.png'))
  print(text)


if __name__ == '__main__':
  main()
