"""Does an episode's outcome depend on which other rows share the evaluation?

The sight switcher alone, then beside pi1, 8 episodes from the same keys at N = 2, 120
meta-steps. Prints each episode's return under both and the first low-level step where
its position differs. When the evaluator vmapped rows and episodes together (a batch
twice the size beside pi1) they parted on the CPU (2026-12-20): 1e-8 to 1e-4 m within 44
steps, up to 2.2 m later (docs/RESULTS.md). Rows now run one after another, each as a
batch of its own episodes, and the two agree exactly.

Then the physics alone: vmapped `mjx.step` of the same Turtlebot states, 5 steps at a
constant control, in batches of 1, 8 and 64, at the model's solver tolerance and at 0
(no early exit): how far the first element's qpos moves with the batch size (CPU,
2026-12-20: 3.9e-6 m for 1 against 8, 1.2e-4 m for 8 against 64, both tolerances).

    python experiments/batch_pairing.py       # from the repo root; ~2 min on 2 cores
"""

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

import mjxnav
from mjxnav import evaluation, hier

LOW = ['mjxnav/assets/turtlebot/pi1', 'mjxnav/assets/turtlebot/pi2']


def sight_episodes(policies, episodes=8, meta_steps=120, seed=1):
  meta, selectors, _ = evaluation.build('turtlebot-compound', LOW, 2, None, policies=policies)
  evaluate = hier.make_evaluator(meta, selectors, episodes, max_meta_steps=meta_steps,
                                 keep_traces=episodes)
  return evaluate(jax.random.PRNGKey(seed))[evaluation.HANDCRAFTED_SIGHT]


def main():
  alone, beside = sight_episodes(['sight']), sight_episodes(['sight', 'pi1'])
  print('returns, alone: ', np.asarray(alone.returns))
  print('returns, beside:', np.asarray(beside.returns))
  gap = np.abs(np.asarray(alone.trace_xy) - np.asarray(beside.trace_xy)).max(-1)  # (E, T)
  for e, row in enumerate(gap):
    nz = np.nonzero(row > 0)[0]
    first = int(nz[0]) if len(nz) else None
    print(f'episode {e}: first differing low-level step {first}, '
          f'gap there {row[first] if first is not None else 0:.2e} m, largest {row.max():.3f} m')
  physics_gap()


def physics_gap(steps=5, ctrl=2.0):
  env = mjxnav.make('turtlebot-compound')
  start = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 64)).pipeline_state
  for tolerance in (float(env.mjx_model.opt.tolerance), 0.0):
    model = env.mjx_model.replace(opt=env.mjx_model.opt.replace(tolerance=tolerance))

    def run(d):
      d = d.replace(ctrl=jnp.full_like(d.ctrl, ctrl))
      for _ in range(steps):
        d = mjx.step(model, d)
      return d.qpos

    batched = jax.jit(jax.vmap(run))
    first = {n: np.asarray(batched(jax.tree.map(lambda x, n=n: x[:n], start))[0])
             for n in (1, 8, 64)}
    print(f'physics, tolerance {tolerance:g}: batch 1 vs 8 {np.abs(first[1] - first[8]).max():.2e} m, '
          f'8 vs 64 {np.abs(first[8] - first[64]).max():.2e} m')


if __name__ == '__main__':
  main()
