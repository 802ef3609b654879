"""Layout 28 again for the learned meta-policy and the sight switcher, now keeping every
episode's trace: in the episodes that end at the corner 12.5 m along, what does each
run in its last steps, after its last stretch of 10 or more pi1 steps? (The layout
sweep kept one trace.)
Checks first that the episodes are those of the sweep (the same returns).

    python docs/results/cpu-2026-12-21-heldout32/corner_all28.py   # from the repo root
"""
import json
import time

import jax
import numpy as np

from mjxnav import evaluation, hier

A = 'mjxnav/assets/turtlebot/'
OUT = 'docs/results/cpu-2026-12-21-heldout32/'
t0 = time.time()
swept = np.load(OUT + 'layout28.npz')
kwargs = {**evaluation._eval_env_kwargs(evaluation.read_meta_spec(A + 'meta_n2'), None), 'course_seed': 28}
meta, selectors, names = evaluation.build('turtlebot-compound', [A + 'pi1', A + 'pi2'], 1, A + 'meta_n2',
                                          None, kwargs, policies=['learned', 'sight'])
res = hier.make_evaluator(meta, selectors, 128, keep_traces=128)(jax.random.PRNGKey(2))
report = {}
traces = {}
for i, name in enumerate(swept['policies'][:2]):
  r = res[str(name)]
  np.testing.assert_array_equal(r.returns, swept['returns'][i])  # the sweep's episodes
  e = r.end_xy
  corner = (np.abs(e[:, 0] + 2.9) < 0.35) & (np.abs(e[:, 1] - 3.55) < 0.35) & (r.success == 0)
  tails, pi2_in_tail, pi1_before = [], [], []
  for ep in np.nonzero(corner)[0]:
    a = r.trace_active[ep]
    a = a[a >= 0]
    # The tail: the steps after the last run of 10 or more pi1 steps in a row (the
    # whole episode if there is none), and that run's length.
    run_end, run_len, t = None, 0, len(a) - 1
    while t >= 0:
      if a[t] == 0:
        u = t
        while u >= 0 and a[u] == 0:
          u -= 1
        if t - u >= 10:
          run_end, run_len = t, t - u
          break
        t = u
      else:
        t -= 1
    tail = a[run_end + 1:] if run_end is not None else a
    tails.append(len(tail))
    pi2_in_tail.append(int((tail == 1).sum()))
    pi1_before.append(run_len)
  q = lambda x: [int(np.percentile(x, p)) for p in (10, 50, 90)] if x else []
  report[str(name)] = {'corner_failures': int(corner.sum()),
                       'tail_steps_p10_50_90': q(tails), 'pi2_steps_in_tail_p10_50_90': q(pi2_in_tail),
                       'ending_with_no_pi2_in_tail': int(sum(k == 0 for k in pi2_in_tail)),
                       'pi1_run_before_tail_p10_50_90': q(pi1_before)}
  traces[evaluation.short_name(str(name))] = (r.trace_active.astype(np.int8), corner)
  print(name, report[str(name)])
report['wall_s'] = round(time.time() - t0)
np.savez_compressed(OUT + 'corner_all28_traces.npz', **{f'{k}_{f}': v[i] for k, v in traces.items()
                    for i, f in enumerate(('active', 'corner'))})
open(OUT + 'corner_all28.json', 'w').write(json.dumps(report, indent=1))
