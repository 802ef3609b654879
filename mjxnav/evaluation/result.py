"""`EvalResult`: the per-episode outcomes of one row of an evaluation."""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from mjxnav.errors import ConfigError
from mjxnav.evaluation.stats import Z95, mean_ci95


@dataclasses.dataclass(frozen=True)


class EvalResult:
  """Per-episode outcomes of one selector (numpy): return, success, length (low-level
  steps), collision, where the episode ended; and traces of the first `keep_traces`
  episodes."""
  name: str
  returns: np.ndarray
  success: np.ndarray
  length: np.ndarray
  collision: np.ndarray
  end_xy: np.ndarray  # (E, 2) the robot's position when the episode ended
  end_progress: np.ndarray  # (E,) info['progress'] there; NaN for envs without one
  end_active: np.ndarray  # (E,) the policy running when it ended (-1: none ran)
  trace_xy: np.ndarray  # (E, T*N, 2)
  trace_active: np.ndarray  # (E, T*N) policy index, -1 after the episode ended
  trace_region: np.ndarray  # (E, T*N)

  def summary(self, first: int | None = None) -> dict[str, float]:
    def head(a):  # the first `first` episodes (all without it)
      return a[:first] if first else a
    r, s = head(self.returns), head(self.success)
    n = len(r)
    # 95% confidence intervals: normal for the mean return, Wilson for success.
    half = mean_ci95(r)
    # In float64: a float32 rate of 1 gave an upper bound of 0.99999994, below the rate.
    p = float(np.mean(s, dtype=np.float64))
    z = Z95
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    width = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    ok = s > 0
    prog, active = head(self.end_progress), head(self.end_active)
    # How the failures ended: collided (under which policy: index into the meta-env's
    # policies), or not (the time limit, or a physics fault).
    hit = ~ok & (head(self.collision) > 0)
    # Where the return comes from: the paper's reward pays per step driven, so a long
    # failed episode can score near a success; these split it (None: no such episode,
    # or an env without progress).
    return {'episodes': n, 'return_mean': float(r.mean()), 'return_ci95': float(half),
            'success_rate': p, 'success_ci95_lo': float(np.clip(centre - width, 0.0, p)),
            'success_ci95_hi': float(np.clip(centre + width, p, 1.0)),
            'length_mean': float(head(self.length).mean()),
            'return_mean_success': float(r[ok].mean()) if ok.any() else None,
            'return_mean_failure': float(r[~ok].mean()) if (~ok).any() else None,
            'progress_mean': float(np.mean(prog)) if np.isfinite(prog).all() else None,
            'collision_rate': float(hit.mean()), 'out_of_time_rate': float((~ok & ~hit).mean()),
            'collisions_by_policy': np.bincount(active[hit & (active >= 0)].astype(int)).tolist()}


def concat_results(results: Sequence[EvalResult]) -> EvalResult:
  """The episodes of several `EvalResult`s of one selector as one (e.g. one row pooled
  over layouts); the first one's name."""
  if not results:
    raise ConfigError('concat_results needs at least one result')
  fields = [f.name for f in dataclasses.fields(EvalResult) if f.name != 'name']
  return EvalResult(results[0].name, **{f: np.concatenate([getattr(r, f) for r in results])
                                        for f in fields})
