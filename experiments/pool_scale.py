"""Does a layout pool's size cost its compile? (docs/PERFORMANCE.md, layout pools)

The pool's stacked tables are constants of the compiled step. For each pool size given
(default 1 8 32 128; layouts 100, 101, ...), builds `turtlebot-compound` at 64x48 on that
pool and times building the env, lowering and compiling a jitted 4-step rollout of 16
envs, and running it.

  python experiments/pool_scale.py [SIZE ...]
"""

import sys
import time

import jax
import jax.numpy as jnp

import mjxnav

NUM_ENVS, STEPS = 16, 4


def main(sizes):
  for n in sizes:
    t = time.perf_counter()
    env = mjxnav.make('turtlebot-compound', layout_pool=tuple(range(100, 100 + n))).unwrapped
    t_build = time.perf_counter() - t
    nbytes = env.table_bytes
    keys = jax.random.split(jax.random.PRNGKey(0), NUM_ENVS)

    def rollout(keys):
      s = jax.vmap(env.reset)(keys)

      def body(s, _):
        s = jax.vmap(env.step)(s, jnp.zeros(NUM_ENVS, jnp.int32))
        return s, s.reward
      return jax.lax.scan(body, s, None, length=STEPS)[1]

    t = time.perf_counter()
    lowered = jax.jit(rollout).lower(keys)
    t_lower = time.perf_counter() - t
    t = time.perf_counter()
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t
    jax.block_until_ready(compiled(keys))
    t = time.perf_counter()
    jax.block_until_ready(compiled(keys))
    t_run = time.perf_counter() - t
    print(f'pool {n:4d}: tables {nbytes / 1e6:7.1f} MB, build {t_build:6.1f} s, '
          f'lower {t_lower:5.1f} s, compile {t_compile:6.1f} s, run {t_run:5.2f} s', flush=True)


if __name__ == '__main__':
  main([int(a) for a in sys.argv[1:]] or [1, 8, 32, 128])
