"""The learned meta-policy with a switching margin: it keeps the running policy unless
another's Q-value beats it by more than `margin` (margin 0: the learned row itself), on
one layout's 128 episodes (seed 2, N = 1), with the sight switcher's row beside them
when --sight is given. On layout 28 it also counts the failures at the corner 12.5 m
along, as corner_all28.py does: does the late flicker to pi2 cause them? On the training
layout (0): does switching less often cost the learned meta-policy anything?

    python docs/results/cpu-2026-12-21-heldout32/switching_margin.py 28 0 0.1 0.3           # 902 s
    python docs/results/cpu-2026-12-21-heldout32/switching_margin.py 0 0 0.1 0.3 --sight    # 859 s
"""
import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import evaluation, hier, runner

A = 'mjxnav/assets/turtlebot/'
p = argparse.ArgumentParser()
p.add_argument('layout', type=int)
p.add_argument('margins', type=float, nargs='+')
p.add_argument('--sight', action='store_true')
args = p.parse_args()
t0 = time.time()
spec = evaluation.read_meta_spec(A + 'meta_n2')
kwargs = {**evaluation._eval_env_kwargs(spec, None), 'course_seed': args.layout}
meta, built, _ = evaluation.build('turtlebot-compound', [A + 'pi1', A + 'pi2'], 1, A + 'meta_n2',
                                  None, kwargs, policies=['sight'])
params, info = runner.load_policy(A + 'meta_n2')
net = runner.greedy_policy(params, info).network


def with_margin(margin):
  def select(obs, info, key):
    q = net.apply(params, obs[None])[0]
    best = jnp.argmax(q).astype(jnp.int32)
    cur = info['active']
    keep = (cur >= 0) & (q[best] - q[jnp.maximum(cur, 0)] <= margin)
    return jnp.where(keep, cur, best)
  return select


selectors = {f'margin {m}': with_margin(m) for m in args.margins}
if args.sight:  # rows run one after another: the margin rows are the same without it
  selectors['sight'] = built[evaluation.HANDCRAFTED_SIGHT]
res = hier.make_evaluator(meta, selectors, 128, keep_traces=128)(jax.random.PRNGKey(2))
out = {}
for name, r in res.items():
  e, s = r.end_xy, r.summary()
  corner = ((np.abs(e[:, 0] + 2.9) < 0.35) & (np.abs(e[:, 1] - 3.55) < 0.35) & (r.success == 0)
            if args.layout == 28 else None)
  a = r.trace_active
  ok = a >= 0
  switches = ((a[:, 1:] != a[:, :-1]) & ok[:, 1:] & ok[:, :-1]).sum(1)
  out[name] = {'return': s['return_mean'], 'success': s['success_rate'],
               'corner_failures': int(corner.sum()) if corner is not None else None,
               'switches_mean': float(switches.mean()), 'returns': r.returns.tolist(),
               'succ': r.success.tolist()}
  print(name, {k: v for k, v in out[name].items() if k not in ('returns', 'succ')}, flush=True)
out['wall_s'] = round(time.time() - t0)
json.dump(out, open(f'docs/results/cpu-2026-12-21-heldout32/switching_margin{args.layout}.json', 'w'))
print('wall', out['wall_s'])
