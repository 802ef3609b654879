"""Does an episode's outcome depend on which other rows share the evaluation?

The sight switcher alone, then beside pi1 (a batch twice the size), 8 episodes from the
same keys at N = 2, 120 meta-steps. Prints each episode's return under both and the
first low-level step where its position differs. On the CPU (2026-12-20) they part:
1e-8 to 1e-4 m within 44 steps, up to 2.2 m later (docs/RESULTS.md).

    python experiments/batch_pairing.py       # from the repo root; ~1 min on 2 cores
"""

import jax
import numpy as np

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


if __name__ == '__main__':
  main()
