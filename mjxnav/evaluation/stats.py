"""The statistics of evaluations: intervals, paired differences, pooling, and where
along a course episodes end. Every 95% interval is normal (means) or Wilson (success
rates, `EvalResult.summary`), except across layouts (Student t)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from scipy import stats as scipy_stats

from mjxnav import arena
from mjxnav.errors import ConfigError


Z95 = 1.96  # the normal quantile of every 95% interval here (`pool_paired` inverts it)


def mean_ci95(x: np.ndarray) -> float:
  """Half-width of the normal 95% interval of the mean of `x` (NaN for one sample)."""
  n = len(x)
  return float(Z95 * x.std(ddof=1) / np.sqrt(n)) if n > 1 else float('nan')


def rates_agree(p_a: float, p_b: float, n: int) -> bool:
  """Whether two success rates (fractions), each of its own n episodes, do not differ
  at 95% (the normal interval of the difference of two independent proportions)."""
  sd = np.sqrt((p_a * (1 - p_a) + p_b * (1 - p_b)) / n)
  return bool(abs(p_a - p_b) <= Z95 * sd + 1e-9)


def paired_difference(a, b) -> dict[str, float]:
  """`a` minus `b` (`EvalResult`s), episode by episode: both must have played the same
  episodes (the rows of one `make_evaluator` call, or of calls with the same key, episode count,
  env and devices). Normal 95% intervals of the mean per-episode difference, which is
  tighter than comparing the two rows' own intervals when episodes correlate.

  Returns return_diff, return_diff_ci95, success_diff (a fraction) and its ci95, and
  the discordant episodes: only_a (a succeeded, b did not) and only_b.
  """
  if a.returns.shape != b.returns.shape:
    raise ConfigError(f'paired rows need the same episodes: {a.name} has '
                      f'{len(a.returns)}, {b.name} {len(b.returns)}')
  dr = a.returns.astype(np.float64) - b.returns
  sa, sb = a.success > 0, b.success > 0
  ds = sa.astype(np.float64) - sb
  return {'episodes': len(dr), 'return_diff': float(dr.mean()), 'return_diff_ci95': mean_ci95(dr),
          'success_diff': float(ds.mean()), 'success_diff_ci95': mean_ci95(ds),
          'only_a': int((sa & ~sb).sum()), 'only_b': int((sb & ~sa).sum())}


def pool_paired(diffs: Sequence[Mapping[str, float]]) -> dict[str, float]:
  """`paired_difference` over the episodes of several disjoint sets together, from each
  set's own summary (e.g. layouts evaluated in separate runs, whose episodes were not
  kept): a set's mean, 95% half-width and count fix the sum and the sum of squares of
  its per-episode differences, so the result equals `paired_difference` of the
  concatenated episodes (to rounding). Each set needs two or more episodes."""
  if not diffs:
    raise ConfigError('pool_paired needs at least one set of paired differences')
  n = np.array([d['episodes'] for d in diffs], np.float64)
  if n.min() < 2:
    raise ConfigError(f'pool_paired needs two or more episodes a set, got {n.astype(int).tolist()}')
  out: dict[str, float] = {'episodes': int(n.sum())}
  for what in ('return_diff', 'success_diff'):
    mean = np.array([d[what] for d in diffs], np.float64)
    sd = np.array([d[f'{what}_ci95'] for d in diffs], np.float64) * np.sqrt(n) / Z95
    squares = ((n - 1) * sd ** 2 + n * mean ** 2).sum()
    pooled_mean = (n * mean).sum() / n.sum()
    var = max((squares - n.sum() * pooled_mean ** 2) / (n.sum() - 1), 0.0)
    out[what] = float(pooled_mean)
    out[f'{what}_ci95'] = float(Z95 * np.sqrt(var / n.sum()))
  out['only_a'] = int(sum(d['only_a'] for d in diffs))
  out['only_b'] = int(sum(d['only_b'] for d in diffs))
  return out


def paired_against(results: Mapping, reference: str) -> dict[str, dict]:
  """{name: paired_difference(results[reference], row)} for every other row; {} when
  `reference` is not among the rows or is the only one."""
  if reference not in results:
    return {}
  return {name: paired_difference(results[reference], r)
          for name, r in results.items() if name != reference}


def across_layouts(rows: Sequence[dict], name: str) -> dict[str, float]:
  """The learned row's lead over row `name` with the layouts as the samples: the mean
  of the per-layout differences and its Student-t 95% interval (layouts - 1 degrees of
  freedom; NaN for one layout). The pooled interval (`paired_difference` over every
  episode) says how sure the lead is on these layouts; this one, on another layout
  drawn like them, and is the wider when the lead changes from layout to layout."""
  diffs = [r['paired_learned_minus'] for r in rows
           if r['policy'] == name and 'paired_learned_minus' in r]
  n = len(diffs)
  t = float(scipy_stats.t.ppf(0.975, n - 1)) if n > 1 else float('nan')

  def half(x):
    return float(t * np.std(x, ddof=1) / np.sqrt(n)) if n > 1 else float('nan')
  dr = np.array([d['return_diff'] for d in diffs])
  ds = np.array([d['success_diff'] for d in diffs])
  return {'layouts': n, 'return_diff': float(dr.mean()), 'return_diff_ci95': half(dr),
          'success_diff': float(ds.mean()), 'success_diff_ci95': half(ds),
          'layouts_ahead_in_success': int((ds > 0).sum()),
          'layouts_behind_in_success': int((ds < 0).sum())}


def reached_blocks(results, course) -> dict[str, dict[str, float]]:
  """Per selector, the fraction of its episodes that got into each block of the
  course after the first ('dark 1', 'brick 2', ...; blocks numbered per theme) and
  that reached the goal: where along the course the episodes are lost."""
  seen: dict[str, int] = {}
  starts = []
  for s0, _, region in course.region_spans():
    theme = arena.THEMES[region].name
    seen[theme] = seen.get(theme, 0) + 1
    starts.append((f'{theme} {seen[theme]}', s0))
  out = {}
  for sel, r in results.items():
    got = np.where(r.success > 0, course.length, r.end_progress * course.length)
    out[sel] = {label: float((got >= s0).mean()) for label, s0 in starts[1:]}
    out[sel]['goal'] = float((r.success > 0).mean())
  return out
