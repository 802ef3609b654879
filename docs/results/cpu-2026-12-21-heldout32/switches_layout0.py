"""Where the learned meta-policy switches on the training layout (layout 0, N = 1, the
128 episodes of switching_margin.py on layout 0): per region theme, the share of steps under pi2,
switches per 100 steps, and the lengths of its pi2 stretches in the light theme.
Checks first that the episodes are switching_margin.py's on layout 0 (the same returns).

    python docs/results/cpu-2026-12-21-heldout32/switches_layout0.py   # from the repo root
"""
import json
import time

import jax
import numpy as np

from mjxnav import evaluation, hier

A = 'mjxnav/assets/turtlebot/'
OUT = 'docs/results/cpu-2026-12-21-heldout32/'
t0 = time.time()
kwargs = {**evaluation._eval_env_kwargs(evaluation.read_meta_spec(A + 'meta_n2'), None), 'course_seed': 0}
meta, selectors, _ = evaluation.build('turtlebot-compound', [A + 'pi1', A + 'pi2'], 1, A + 'meta_n2',
                                      None, kwargs, policies=['learned'])
r = hier.make_evaluator(meta, selectors, 128, keep_traces=128)(jax.random.PRNGKey(2))[evaluation.LEARNED]
np.testing.assert_array_equal(r.returns, json.load(open(OUT + 'switching_margin0.json'))['margin 0.0']['returns'])
a, reg = r.trace_active, r.trace_region
alive = a >= 0
switch = np.zeros_like(alive)
switch[:, 1:] = (a[:, 1:] != a[:, :-1]) & alive[:, 1:] & alive[:, :-1]
report = {}
for theme in (0, 1):  # region 0: the light (brick) theme, pi1's; 1: the dark theme, pi2's
  here = alive & (reg == theme)
  stretches = []  # lengths of the pi2 runs that start in this theme
  for e in range(a.shape[0]):
    t, row = 0, a[e]
    while t < row.size:
      if row[t] == 1 and here[e, t] and (t == 0 or row[t - 1] != 1):
        u = t
        while u < row.size and row[u] == 1:
          u += 1
        stretches.append(u - t)
        t = u
      else:
        t += 1
  s = np.array(stretches)
  report[f'theme {theme}'] = {
      'steps': int(here.sum()), 'pi2_share': float((a[here] == 1).mean()),
      'switches_per_100_steps': float(100 * switch[here].sum() / here.sum()),
      'pi2_stretches': int(s.size),
      'pi2_stretch_p10_50_90': [int(np.percentile(s, p)) for p in (10, 50, 90)] if s.size else [],
      'pi2_stretches_of_1_or_2_steps': int((s <= 2).sum())}
  print(theme, report[f'theme {theme}'])
report['wall_s'] = round(time.time() - t0)
open(OUT + 'switches_layout0.json', 'w').write(json.dumps(report, indent=1))
