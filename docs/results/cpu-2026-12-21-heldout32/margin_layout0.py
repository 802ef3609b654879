"""corner_margin28.py's switching margins on another layout, with the sight switcher's
row beside them: on the training layout (0), does switching less often cost the learned
meta-policy anything?

    python docs/results/cpu-2026-12-21-heldout32/margin_layout0.py 0 0 0.1 0.3   # 859 s
"""
import json, sys, time
import jax, jax.numpy as jnp, numpy as np
from mjxnav import evaluation, hier, runner

A = 'mjxnav/assets/turtlebot/'
layout = int(sys.argv[1]); margins = [float(m) for m in sys.argv[2:]]
t0 = time.time()
spec = evaluation.read_meta_spec(A + 'meta_n2')
kwargs = {**evaluation._eval_env_kwargs(spec, None), 'course_seed': layout}
meta, sel, names = evaluation.build('turtlebot-compound', [A + 'pi1', A + 'pi2'], 1, A + 'meta_n2',
                                    None, kwargs, policies=['learned', 'sight'])
params, info = runner.load_policy(A + 'meta_n2')
net = runner.greedy_policy(params, info).network
def hyst(margin):
  def select(obs, info, key):
    q = net.apply(params, obs[None])[0]
    best = jnp.argmax(q).astype(jnp.int32)
    cur = info['active']
    keep = (cur >= 0) & (q[best] - q[jnp.maximum(cur, 0)] <= margin)
    return jnp.where(keep, cur, best)
  return select
sels = {f'margin {m}': hyst(m) for m in margins}; sels['sight'] = sel[evaluation.HANDCRAFTED_SIGHT]
res = hier.make_evaluator(meta, sels, 128, keep_traces=128)(jax.random.PRNGKey(2))
out = {}
for n, r in res.items():
  e = r.end_xy
  s = r.summary()
  corner = (np.abs(e[:, 0] + 2.9) < 0.35) & (np.abs(e[:, 1] - 3.55) < 0.35) & (r.success == 0) if layout == 28 else None
  a = r.trace_active; a_ok = a >= 0
  switches = ((a[:, 1:] != a[:, :-1]) & a_ok[:, 1:] & a_ok[:, :-1]).sum(1)
  out[n] = {'return': s['return_mean'], 'success': s['success_rate'],
            'corner_failures': int(corner.sum()) if corner is not None else None,
            'switches_mean': float(switches.mean()), 'returns': r.returns.tolist(),
            'succ': r.success.tolist()}
  print(n, {k: v for k, v in out[n].items() if k not in ('returns', 'succ')}, flush=True)
out['wall_s'] = round(time.time() - t0)
json.dump(out, open(f'docs/results/cpu-2026-12-21-heldout32/margin_layout{layout}.json', 'w'))
print('wall', out['wall_s'])
