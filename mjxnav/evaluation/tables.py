"""The tables as markdown: the paper's table, paired differences, blocks reached, the
layout sweep and the N sweep."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from mjxnav.evaluation.result import EvalResult
from mjxnav.evaluation.rows import LEARNED
from mjxnav.evaluation.stats import paired_against


def format_table(results: Mapping[str, EvalResult], first: int | None = 10,
                 fmt: str = 'markdown') -> str:
  """The paper's table: average cumulative reward and success, over the first
  `first` episodes (the paper's 10) and over all episodes with 95% intervals."""
  rows = []
  for name, r in results.items():
    a = r.summary(first)
    b = r.summary()
    rows.append((name, a['return_mean'], 100 * a['success_rate'], b['episodes'],
                 b['return_mean'], b['return_ci95'], 100 * b['success_rate'],
                 100 * b['success_ci95_lo'], 100 * b['success_ci95_hi']))
  head = (f'| policy | reward ({first or "all"} ep.) | success ({first or "all"} ep.) | '
          'episodes | reward (all, 95% CI) | success (all, 95% CI) |')
  lines = [head, '|' + '---|' * 6]
  for n, r10, s10, e, r, rci, s, slo, shi in rows:
    lines.append(f'| {n} | {r10:.1f} | {s10:.0f}% | {e} | {r:.1f} ± {rci:.1f} | '
                 f'{s:.1f}% [{slo:.1f}, {shi:.1f}] |')
  return '\n'.join(lines)


def format_paired(results: Mapping[str, EvalResult], reference: str) -> str:
  """`paired_difference` of row `reference` against every other row, as markdown."""
  lines = [f'{reference}, minus each other row, episode by episode (95% CI):', '',
           '| against | reward difference | success difference (points) | '
           'only this row succeeds / only the other |', '|---|---|---|---|']
  for name, d in paired_against(results, reference).items():
    lines.append(f'| {name} | {d["return_diff"]:+.1f} ± {d["return_diff_ci95"]:.1f} | '
                 f'{100 * d["success_diff"]:+.1f} ± {100 * d["success_diff_ci95"]:.1f} | '
                 f'{d["only_a"]} / {d["only_b"]} |')
  return '\n'.join(lines)


def format_reached(reached: dict[str, dict[str, float]]) -> str:
  """Markdown: selectors x blocks, the % of episodes that got into each."""
  cols = list(next(iter(reached.values())))
  lines = ['Episodes that got into each block of the course (%):', '',
           '| policy | ' + ' | '.join(cols) + ' |', '|---|' + '---|' * len(cols)]
  for sel, row in reached.items():
    lines.append(f'| {sel} | ' + ' | '.join(f'{100 * row[c]:.1f}' for c in cols) + ' |')
  return '\n'.join(lines)


def format_layout_table(rows: Sequence[dict], env_name: str = '', episodes: int | None = None) -> str:
  """Selectors x layouts: success % and mean reward per layout, and their mean."""
  seeds = sorted({r['course_seed'] for r in rows})
  names = list(dict.fromkeys(r['policy'] for r in rows))
  at = {(r['policy'], r['course_seed']): r for r in rows}
  head = f'{env_name} layouts (course_seed), {episodes} episodes each from the start\n\n' if env_name else ''
  lines = ['| policy | ' + ' | '.join(f'layout {s}: reward / success' for s in seeds) +
           ' | mean reward | mean success |', '|---|' + '---|' * (len(seeds) + 2)]
  for n in names:
    cells = [at[(n, s)] for s in seeds]
    lines.append(f'| {n} | ' + ' | '.join(
        f'{c["return_mean"]:.1f} ± {c["return_ci95"]:.1f} / {100 * c["success_rate"]:.1f}%'
        for c in cells) + f' | {np.mean([c["return_mean"] for c in cells]):.1f} | '
        f'{100 * np.mean([c["success_rate"] for c in cells]):.1f}% |')
  return head + '\n'.join(lines)


def _paired_cell(d: dict) -> str:
  return (f'{d["return_diff"]:+.1f} ± {d["return_diff_ci95"]:.1f} / '
          f'{100 * d["success_diff"]:+.1f} ± {100 * d["success_diff_ci95"]:.1f} pts')


def format_layout_paired(rows: Sequence[dict], pooled: dict[str, dict],
                         across: dict[str, dict] | None = None) -> str:
  """The learned row minus each other row per layout (rows' `paired_learned_minus`),
  over all layouts' episodes together (`pooled`) and, with `across`
  (`across_layouts`), with the layouts as the samples; as markdown."""
  seeds = sorted({r['course_seed'] for r in rows})
  at = {(r['policy'], r['course_seed']): r['paired_learned_minus']
        for r in rows if 'paired_learned_minus' in r}
  extra = bool(across)
  lines = [f'{LEARNED}, minus each other row, episode by episode: reward / success '
           '(95% CI)' + ('; the last column takes the layouts as the samples (Student t), '
                         'for a layout not yet seen' if extra else ''), '',
           '| against | ' + ' | '.join(f'layout {s}' for s in seeds) + ' | all layouts |' +
           (' across layouts |' if extra else ''),
           '|---|' + '---|' * (len(seeds) + 1 + extra)]
  for name, d in pooled.items():
    lines.append(f'| {name} | ' + ' | '.join(_paired_cell(at[(name, s)]) for s in seeds) +
                 f' | {_paired_cell(d)} |' +
                 (f' {_paired_cell(across[name])}, ahead on {across[name]["layouts_ahead_in_success"]}'
                  f' of {across[name]["layouts"]} |' if extra else ''))
  return '\n'.join(lines)


def format_sweep_n(rows: Sequence[dict], env_name: str = '', episodes: int | None = None) -> str:
  """Per N and selector: reward and success with 95% intervals, and the learned row
  minus this row, episode by episode, where both ran."""
  head = f'{env_name}: against N, {episodes} episodes each from the start\n\n' if env_name else ''
  lines = [f'| N | policy | reward (95% CI) | success (95% CI) | {LEARNED} minus this row: '
           'reward / success |', '|---|---|---|---|---|']
  for r in rows:
    d = r.get('paired_learned_minus')
    lines.append(f'| {r["n_steps"]} | {r["policy"]} | {r["return_mean"]:.1f} ± '
                 f'{r["return_ci95"]:.1f} | {100 * r["success_rate"]:.1f}% '
                 f'[{100 * r["success_ci95_lo"]:.1f}, {100 * r["success_ci95_hi"]:.1f}] | '
                 f'{_paired_cell(d) if d else ""} |')
  return head + '\n'.join(lines)
