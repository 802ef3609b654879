"""How much the demo's learned row depends on the meta-training seed.

`make demo` trains its meta-policy for a fixed `demo.META_STEPS` meta-steps (seed 0);
this trains the same with other seeds and evaluates the learned row alone on the same
episodes as the demo's table (40, seed 0), one seed after another:

    python experiments/demo_seeds.py --seeds 0 1 2 3 4 --out runs/demo_seeds

Writes --out/seed{S}/ (the run and its table) and summary.md, rewritten after each seed.
2026-12-20, 2 cores, mujoco 4.2.0: 45.0, 52.5, 67.5, 52.5, 55.0% success (~3 min a seed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mjxnav import demo, evaluation  # noqa: E402


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
  p.add_argument('--steps', type=int, default=demo.META_STEPS, help='meta-steps of training')
  p.add_argument('--episodes', type=int, default=40)
  p.add_argument('--out', default='runs/demo_seeds')
  args = p.parse_args(argv)
  low = demo.shipped_policies()
  if low is None:
    raise SystemExit('the shipped pi1 and pi2 are missing (mjxnav/assets/turtlebot)')
  out = Path(args.out)
  lines = ['| seed | meta-steps | training s | reward (95% CI) | success (95% CI) |',
           '|---|---|---|---|---|']
  for seed in args.seeds:
    run_dir = out / f'seed{seed}'
    t0 = time.perf_counter()
    res = demo.train_meta(low, run_dir, steps=args.steps, seed=seed, resume=False,
                          progress=False)
    train_s = time.perf_counter() - t0
    rec = evaluation.eval_table(demo.ENV, low, str(run_dir), str(run_dir / 'table'),
                                n_steps=demo.N_STEPS, episodes=args.episodes, video=False,
                                policies=['learned'])
    r = rec['results'][evaluation.LEARNED]
    lo, hi = r['success_ci95_lo'], r['success_ci95_hi']
    lines.append(f'| {seed} | {res.env_steps:,} | {train_s:.0f} | {r["return_mean"]:.1f} ± '
                 f'{r["return_ci95"]:.1f} | {100 * r["success_rate"]:.1f}% '
                 f'[{100 * lo:.1f}, {100 * hi:.1f}] |')
    (out / 'summary.md').write_text('\n'.join(lines) + '\n')
    print(lines[-1], flush=True)
  print(json.dumps({'summary': str(out / 'summary.md')}))


if __name__ == '__main__':
  main()
