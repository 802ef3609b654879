"""The shipped Turtlebot policies on compound layouts none of them trained on, without
the table on the training layout (which `mjxnav eval-table --course-seeds` runs first).

One `evaluation.sweep_layouts` call: each layout's episodes are kept in
OUT/layouts/layout{seed}.npz, so an interrupted run, run again, goes on where it
stopped. Two processes on two cores can split the seeds (give each its own --out);
`mjxnav combine-layouts` then tabulates their runs together.

    python experiments/heldout_layouts.py --out runs/heldout17_20 --seeds 17 18 19 20
    mjxnav combine-layouts runs/heldout17_20 runs/heldout24_21 --out runs/heldout17_24
"""

import argparse
import time

from mjxnav import evaluation

SHIPPED = 'mjxnav/assets/turtlebot/'


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--out', required=True)
  p.add_argument('--seeds', type=int, nargs='+', required=True, help='course seeds, in order')
  p.add_argument('--episodes', type=int, default=128)
  p.add_argument('--seed', type=int, default=2, help='episode seed (the same in every layout)')
  p.add_argument('--n-steps', type=int, default=1)
  p.add_argument('--policies', nargs='+', default=['learned', 'sight', 'single'])
  p.add_argument('--meta', default=SHIPPED + 'meta_n2',
                 help='the meta-policy run (default: the shipped one), over the low-level '
                      'policies its meta_env.json names')
  args = p.parse_args(argv)
  t0 = time.time()
  low = evaluation.read_meta_spec(args.meta)['low']
  evaluation.sweep_layouts('turtlebot-compound', low, args.meta, args.out, args.seeds,
                           single=SHIPPED + 'single',
                           episodes=args.episodes, seed=args.seed, n_steps=args.n_steps,
                           policies=args.policies)
  print(f'wall {time.time() - t0:.0f} s')


if __name__ == '__main__':
  main()
