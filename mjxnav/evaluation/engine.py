"""The evaluation engine: many episodes of several meta-policies in one jitted sweep.

`make_evaluator(meta_env, selectors, E)` plays every selector (a meta-policy,
`mjxnav.hier.Selector`) for E fresh episodes of the meta-env, vmapped, with the
episodes split over the devices; `make_n_sweep` does the same at several meta-step
lengths N at once (N as data). Episode i starts from key i of `split(key, E)` for
every selector, so rows are paired samples (`stats.paired_difference`).
"""

from __future__ import annotations

import functools
import math
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec as P

from mjxnav import distributed
from mjxnav.envs.base import State
from mjxnav.errors import ConfigError
from mjxnav.evaluation.result import EvalResult
from mjxnav.hier import MetaEnv, Selector


def make_evaluator(meta_env: MetaEnv, selectors: Mapping[str, Selector], num_episodes: int,
                   max_meta_steps: int | None = None, keep_traces: int = 4, mesh=None,
                   layouts: bool = False, layout_batch: int = 1):
  """Builds one jitted function `run(key) -> {name: arrays}` over all selectors.

  Every selector plays `num_episodes` fresh episodes (vmapped) of at most
  `max_meta_steps` meta-steps (default: the meta-env's episode length). The episodes
  are split over the devices of `mesh` (default: every device; `shard_map`), episode
  i from key i of `split(key, num_episodes)` whatever the device count. Selectors run
  one after another, so a selector's episodes are the same with or without the others.

  `layouts=True`: `run(key, layout)` plays the episodes on `layout`, the
  `layout_arrays()` of an env of the same course padded alike (the low-level env's
  `use_layout`; e.g. the Turtlebot's with `layout_pad`): one compilation serves every
  such layout, with the same episodes as an env built for that layout. With
  `layout_batch` G > 1 it plays G layouts at once (`evaluate_layouts`), G x E episodes
  a batch, which fills a GPU where E alone does not; a layout's episodes then depend on
  G (a batch of another size rounds `mjx.step` apart), never on the other layouts.

  A selector's episodes run as one batch in a `while_loop` (vmapped inside its body)
  that ends when the last of them has ended, not after `max_meta_steps`; the traces
  (of the first `keep_traces` episodes) are written step by step.
  """
  if num_episodes < 1:
    raise ConfigError(f'num_episodes must be >= 1, got {num_episodes}')
  if layouts and not meta_env.env.layouts_as_data:
    raise ConfigError(f'{type(meta_env.env).__name__} cannot take its layout as data '
                      '(layouts_as_data is off)')
  if layout_batch < 1 or (layout_batch > 1 and not layouts):
    raise ConfigError(f'layout_batch must be >= 1, and > 1 only with layouts=True; got '
                      f'{layout_batch}')
  steps = int(max_meta_steps or meta_env.episode_length)
  names = tuple(selectors)
  branches = [lambda o, i, k, f=selectors[n]: jnp.asarray(f(o, i, k), jnp.int32) for n in names]

  def select(which, obs, info, key):
    # One compiled episode serves every selector (a switch, not a copy per selector:
    # compile time stays that of one).
    return jax.lax.switch(which, branches, obs, info, key)

  def episodes(which, keys, layout=None):
    if layout is None:
      return batch_episodes(which, keys)
    with meta_env.env.use_layout(layout):
      return batch_episodes(which, keys)

  def one_step(which, carry, k):
    """One meta-step of one episode; an ended episode stays as it ended."""
    state, done, ret, length, coll, succ = carry
    k_sel, k_step = jax.random.split(k)
    a = select(which, state.obs, state.info, k_sel)
    state = state.replace(info={**state.info, 'rng': k_step})
    nxt = meta_env.step(state, a)
    alive = 1.0 - done
    state2 = jax.tree.map(lambda n, o: jnp.where(done > 0, o, n), nxt, state)
    ret = ret + alive * nxt.reward
    length = length + alive * nxt.info['duration']
    coll = jnp.maximum(coll, alive * nxt.info['collision'])
    succ = jnp.maximum(succ, alive * nxt.info['success'])
    tr = nxt.info['trace']
    live = tr['alive'] * alive > 0
    # Past the episode's end the traces read (0, 0), -1, -1.
    rec = (jnp.where(alive > 0, tr['xy'], 0.0), jnp.where(live, a, -1),
           jnp.where(alive > 0, tr['region'], -1))
    carry = (state2, jnp.maximum(done, nxt.done), ret, length, coll, succ)
    return carry, rec

  def batch_episodes(which, keys):
    """The episodes of keys (E, 2) under selector `which`, as one batch: the loop runs
    over the batch (vmap inside, not around, the `while_loop`: its body is traced
    once) until the last episode has ended, not for `steps` meta-steps."""
    num = keys.shape[0]
    split = jax.vmap(jax.random.split)(keys)
    state = jax.vmap(meta_env.reset)(split[:, 0])
    step_keys = jax.vmap(lambda k: jax.random.split(k, steps))(split[:, 1])  # (E, steps, 2)
    zero = jnp.zeros((num,), jnp.float32)
    carry0 = (state, zero, zero, zero, zero, zero)
    n = meta_env.n_steps
    kt = min(keep_traces, num)  # only the first kt episodes' traces are kept
    blank = (jnp.zeros((kt, steps, n, 2), jnp.float32),
             jnp.full((kt, steps, n), -1, jnp.int32), jnp.full((kt, steps, n), -1, jnp.int32))
    step = jax.vmap(functools.partial(one_step, which))

    def loop_body(tc):
      t, carry, traces = tc
      carry, rec = step(carry, step_keys[:, t])
      traces = tuple(buf.at[:, t].set(jnp.asarray(r[:kt], buf.dtype).reshape(buf.shape[:1] + buf.shape[2:]))
                     for buf, r in zip(traces, rec))
      return t + 1, carry, traces

    _, carry, traces = jax.lax.while_loop(lambda tc: (tc[0] < steps) & (tc[1][1] == 0).any(),
                                          loop_body, (0, carry0, blank))
    traces = tuple(x.reshape((kt, steps * n) + x.shape[3:]) for x in traces)
    final, _, ret, length, coll, succ = carry
    # Nothing moves after done: the final state is where the episode ended, and its
    # `active` the policy of its last meta-step.
    return (ret, succ, length, coll, *jax.vmap(_episode_end)(final.pipeline_state),
            final.info['active'], *traces)

  combos = [(j,) for j in range(len(names))]
  run = _sharded_episodes(episodes, combos, num_episodes, keep_traces, mesh, layouts,
                          layout_batch, batched=True)

  def evaluate(key, layout=None) -> dict[str, EvalResult]:
    if (layout is None) == layouts:
      raise ConfigError('this evaluator takes a layout (made with layouts=True)' if layouts
                        else 'this evaluator plays its env\'s own layout (layouts=False)')
    if layout is None:
      raw = run(key)
    elif layout_batch == 1:
      raw = run(key, layout)
    else:
      return evaluate_layouts(key, [layout])[0]
    return {n: EvalResult(n, *raw[j]) for j, n in enumerate(names)}

  def evaluate_layouts(key, many: Sequence) -> list[dict[str, EvalResult]]:
    """`evaluate(key, layout)` of each of `many` layouts, `layout_batch` at a time (the
    last batch filled up with copies of its first layout, whose results are dropped)."""
    if not layouts:
      raise ConfigError('this evaluator plays its env\'s own layout (layouts=False)')
    out = []
    for i in range(0, len(many), layout_batch):
      group = list(many[i:i + layout_batch])
      if layout_batch == 1:
        out.append(evaluate(key, group[0]))
        continue
      group += [group[0]] * (layout_batch - len(group))
      raw = run(key, jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *group))
      for g in range(min(layout_batch, len(many) - i)):
        out.append({n: EvalResult(n, *(x[g] for x in raw[j])) for j, n in enumerate(names)})
    return out

  evaluate.jitted = run.jitted
  evaluate.evaluate_layouts = evaluate_layouts
  evaluate.layout_batch = layout_batch
  return evaluate


def make_n_sweep(meta_env: MetaEnv, selectors: Mapping[str, Selector], n_values: Sequence[int],
                 num_episodes: int, keep_traces: int = 1, mesh=None):
  """Every selector at every meta-step length N of `n_values`, in one compiled function.

  Episodes run low-level step by step (`MetaEnv.low_step`): a selector picks again
  whenever its policy has run N steps. N is a value per episode, not a scan length, so
  one compilation serves every N (`meta_env.n_steps` is not used), and an episode costs
  the same at every N. An episode at N lasts at most N * ceil(L / N) low-level steps,
  L the env's `episode_length`, as `make_evaluator` on `MetaEnv(env, ..., N)` does;
  all run for the longest of these, masked. Episode i starts from key i for every N
  and selector, split as `make_evaluator` splits it (paired comparisons; with
  deterministic policies and selectors the results equal `make_evaluator`'s).

  Returns `evaluate(key) -> {N: {name: EvalResult}}` (traces per low-level step).
  """
  n_values = [int(n) for n in n_values]
  if not n_values or min(n_values) < 1:
    raise ConfigError(f'meta-step lengths N must be >= 1, got {n_values}')
  if len(set(n_values)) != len(n_values):
    raise ConfigError(f'meta-step lengths N repeat: {n_values}')
  if num_episodes < 1:
    raise ConfigError(f'num_episodes must be >= 1, got {num_episodes}')
  low_len = int(meta_env.env.episode_length)
  limits = [n * math.ceil(low_len / n) for n in n_values]
  steps = max(limits)
  names = tuple(selectors)
  branches = [lambda o, i, k, f=selectors[n]: jnp.asarray(f(o, i, k), jnp.int32) for n in names]
  env = meta_env.env

  def episode(which, n, limit, key):
    k_reset, k_run = jax.random.split(key)
    state = meta_env.reset(k_reset)

    def body(carry, tk):
      t, k = tk
      inner, pstates, active, done, ret, length, coll, succ, last = carry
      k_sel, k_step = jax.random.split(k)
      done = jnp.maximum(done, (t >= limit).astype(jnp.float32))  # the time limit

      def choose(inner):
        # Lazy meta-envs leave obs stale between meta-steps; a pick needs a fresh one.
        obs = env.observation(inner) if meta_env.lazy_obs else inner.obs
        chosen = jax.lax.switch(which, branches, obs, inner.info, k_sel)
        return jnp.clip(chosen, 0, meta_env.num_actions - 1)

      # t and N are the same for every episode of the batch, so this stays a branch
      # under vmap: the frame and the selector's network run only at picks.
      active = jax.lax.cond(t % n == 0, choose, lambda inner: active, inner)
      inner2, pstates2, done2, reward, alive = meta_env.low_step(active, inner, pstates, done, k_step)
      ret = ret + reward
      length = length + alive
      coll = jnp.maximum(coll, alive * inner2.info['collision'])
      succ = jnp.maximum(succ, alive * inner2.info['success'])
      rec = (inner2.info['xy'], jnp.where(alive > 0, active, -1), inner.info['region'])
      last = jnp.where(alive > 0, active, last)
      return (inner2, pstates2, active, done2, ret, length, coll, succ, last), rec

    zero = jnp.zeros((), jnp.float32)
    zi = jnp.zeros((), jnp.int32)
    carry0 = (state.pipeline_state, state.info['pstates'], zi, zero, zero, zero, zero, zero,
              jnp.int32(-1))
    carry, (xy, active, region) = jax.lax.scan(
        body, carry0, (jnp.arange(steps), jax.random.split(k_run, steps)))
    ret, length, coll, succ, last = carry[4:]
    return ret, succ, length, coll, *_episode_end(carry[0]), last, xy, active, region

  combos = [(j, n, lim) for n, lim in zip(n_values, limits) for j in range(len(names))]
  run = _sharded_episodes(episode, combos, num_episodes, keep_traces, mesh)

  def evaluate(key) -> dict[int, dict[str, EvalResult]]:
    raw = run(key)
    out = {}
    for c, (j, n, _) in enumerate(combos):
      out.setdefault(n, {})[names[j]] = EvalResult(names[j], *raw[c])
    return out

  evaluate.jitted = run.jitted
  return evaluate


def _episode_end(inner: State):
  """(xy (2,), progress ()) of a frozen inner state: where its episode ended."""
  progress = inner.info.get('progress', jnp.float32(jnp.nan))
  return inner.info['xy'].astype(jnp.float32), jnp.asarray(progress, jnp.float32)


# Outputs of an evaluated episode that are one per episode (the rest are traces):
# return, success, length, collision, end xy, end progress, end policy.
_PER_EPISODE = 7


def _sharded_episodes(episode, combos, num_episodes, keep_traces, mesh, layouts=False,
                      layout_batch: int = 1, batched: bool = False):
  """`run(key)` -> per combo a tuple of numpy arrays (the `_PER_EPISODE` outcomes:
  (E, ...); traces: (keep_traces, T, ...)) of `episode(*combo, key_i)` over
  episodes i (`layouts`: `run(key, layout)` of `episode(*combo, key_i, layout)`,
  the layout pytree on every device), in one jitted call with the episodes split
  over the devices of `mesh` (default: every device; `shard_map`). Episode i gets key i of
  `split(key, num_episodes)` whatever the device count; every combo plays the same keys.
  The combos run one after another, each as one batch of its episodes, so a combo's
  outcomes are the same whichever other combos share the call (a batch of another size
  rounds `mjx.step` differently, and physics episodes from one key would part); they
  repeat for the same episode count and device count. `layout_batch` G > 1: the layout
  argument holds G layouts (a leading axis), each played by every episode, and every
  output gains that leading axis. `batched`: `episode(*combo, keys)` plays the keys
  (E, 2) of a device as one batch itself (outcomes (E, ...), traces of its first
  episodes), instead of one key that is vmapped here.
  """
  mesh = mesh if mesh is not None else distributed.make_mesh()
  n_dev = distributed.shard_count(mesh)
  padded = -(-num_episodes // n_dev) * n_dev
  # Each device keeps the traces of its first `kt` episodes: the first `keep_traces`
  # of all are then the first `keep_traces` of the concatenation.
  kt = min(keep_traces, padded // n_dev)
  columns = tuple(jnp.asarray(np.array(col)) for col in zip(*combos))

  def shard(keys, *layout):
    # A loop over combos of a vmap over episodes: the combo stays unbatched, so the
    # selector's switch runs one branch (a vmapped index would run every selector on
    # every episode), one episode is compiled for all combos, and each combo's physics
    # batch is its episodes alone.
    def combo_rows(combo):
      play = ((lambda lay: episode(*combo, keys, *lay)) if batched else
              (lambda lay: jax.vmap(lambda k: episode(*combo, k, *lay))(keys)))
      if layout_batch == 1:
        res = play(layout)
        return tuple(res[:_PER_EPISODE]) + tuple(x[:kt] for x in res[_PER_EPISODE:])
      res = jax.vmap(lambda one: play((one,)))(layout[0])
      return tuple(res[:_PER_EPISODE]) + tuple(x[:, :kt] for x in res[_PER_EPISODE:])

    res = jax.lax.map(combo_rows, columns)
    return [tuple(x[c] for x in res) for c in range(len(combos))]

  rows = P(None, distributed.AXIS) if layout_batch > 1 else P(distributed.AXIS)
  sharded = distributed.shard_map(
      shard, mesh, in_specs=(P(distributed.AXIS), P()) if layouts else P(distributed.AXIS),
      out_specs=rows)

  # Results are gathered onto every device (every process can read them).
  @functools.partial(jax.jit, out_shardings=NamedSharding(mesh, P()))
  def jitted(key, *layout):
    keys = jax.random.split(key, num_episodes)
    pad = jnp.zeros((padded - num_episodes,) + keys.shape[1:], keys.dtype)
    out = sharded(jnp.concatenate([keys, pad]), *layout)
    # Traces: no padding episode among them when keep_traces > num_episodes.
    cut = ((lambda x, n: x[:n]) if layout_batch == 1 else (lambda x, n: x[:, :n]))
    return [tuple(cut(x, num_episodes) for x in v[:_PER_EPISODE])
            + tuple(cut(x, min(keep_traces, num_episodes)) for x in v[_PER_EPISODE:])
            for v in out]

  def run(key, *layout):
    return [tuple(np.asarray(x) for x in v) for v in jax.device_get(jitted(key, *layout))]

  run.jitted = jitted
  return run
