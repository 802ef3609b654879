"""Sequencing behaviours: low-level policies, the meta-env, meta-policies, evaluation.

A meta-policy picks one of n low-level policies from the camera image and runs it for
N low-level steps, then picks again (the paper's Fig. 3). Here that is an env:

    meta = MetaEnv(env, [pi1, pi2], n_steps=N)
    state = meta.reset(key)                  # obs: the low-level env's observation
    state = meta.step(state, jnp.int32(1))   # runs pi2 for up to N steps: one lax.scan

`MetaEnv` has the same brax interface as the envs, so the DQN trains on it unchanged
and brax wrappers apply. Its reward is the sum of the N low-level rewards; it stops
accumulating once the low-level episode ends inside the scan; `info['duration']` holds
the number of low-level steps actually run (for the SMDP discount gamma**duration) and
`info['trace']` where each low-level step happened and which policy ran it (for
policy-activation maps).

Meta-policies ("selectors") map (obs, info, key) to a policy index:
  - `greedy_selector(q_apply, params)`: a learned DQN meta-policy;
  - `region_selector(table)`: the hand-crafted baseline (ground-truth region -> policy);
  - `threshold_selector(key, threshold, below, above)`: a hand-crafted switch on a
    privileged scalar of `info` (e.g. the distance to a threatening moving obstacle);
  - `constant_selector(i)`: one low-level policy alone.
`make_evaluator` runs several selectors over many episodes in one jitted sweep;
`make_n_sweep` does the same for several meta-step lengths N at once (N as data).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable, ClassVar, Mapping, Protocol, Sequence, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import _mjx  # noqa: F401  (before brax)
from brax.envs import base as brax_base  # noqa: E402

from mjxnav.errors import ConfigError  # noqa: E402

PolicyState = Any
State = brax_base.State


@runtime_checkable
class LowLevelPolicy(Protocol):
  """A behaviour the meta-policy can run for N steps.

  `init(key) -> pstate` makes its state (any pytree; `()` for stateless policies);
  `act(pstate, obs, key) -> (action, pstate)` picks one env action for one env
  (unbatched; vmap over envs). Both are pure and jit-able. Policies whose states have
  the same pytree structure can hand their state over on a switch (the CPG gaits do:
  the oscillators keep their phase when the gait changes). An optional `uses_obs`
  attribute (default True) says whether `act` reads `obs`: when no policy of a MetaEnv
  does and the env offers `observation(state)`, the N low-level steps skip the
  camera and the meta-step renders once, at its end.
  """

  name: str

  def init(self, key: jax.Array) -> PolicyState:
    ...

  def act(self, pstate: PolicyState, obs: Any, key: jax.Array) -> tuple[jax.Array, PolicyState]:
    ...


@dataclasses.dataclass(frozen=True)
class ConstantPolicy:
  """Always the same env action (a probe, and a baseline for tests)."""
  action: Any
  name: str = 'constant'
  uses_obs: ClassVar[bool] = False

  def init(self, key):
    del key
    return ()

  def act(self, pstate, obs, key):
    del obs, key
    return jnp.asarray(self.action), pstate


def _same_structure(states) -> bool:
  first = jax.tree.structure(states[0])
  shapes = [jax.tree.map(lambda x: (jnp.shape(x), jnp.result_type(x)), s) for s in states]
  return all(jax.tree.structure(s) == first for s in states) and all(
      jax.tree.leaves(s) == jax.tree.leaves(shapes[0]) for s in shapes)


class MetaEnv(brax_base.Env):
  """An env whose action picks a low-level policy to run for `n_steps` steps.

  Args:
    env: the low-level env (unwrapped: `done` is terminal; no time limit inside).
    policies: the low-level policies, index = meta action.
    n_steps: N, low-level steps per meta-step.
    share_state: hand one policy state from policy to policy on a switch (CPG gaits);
      None = share when all policies' states have the same structure and shapes.

  State: `pipeline_state` is the low-level env's State; `obs` its observation;
  `info` copies the low-level info (xy, progress, region, success, collision, fault,
  end_bootstraps, and the keys the env lists in `meta_info_keys`, e.g. privileged
  inputs of a hand-crafted selector) at the end of the meta-step, plus
    pstates   the low-level policy state(s),
    duration  int32 (): low-level steps run in this meta-step (<= N),
    active    int32 (): the policy that ran,
    trace     {'xy': (N, 2), 'region': (N,), 'alive': (N,)} per low-level step
              (and 'obs' (N, *obs_shape) with `trace_obs=True`, for videos; and
              'info': {k: (N, ...)} of the low-level info keys in `trace_info`, as
              they were when each step was taken, like 'obs').
  """

  def __init__(self, env, policies: Sequence[LowLevelPolicy], n_steps: int,
               share_state: bool | None = None, trace_obs: bool = False,
               trace_info: Sequence[str] = (), lazy_obs: bool | None = None):
    if n_steps < 1:
      raise ConfigError(f'the meta-step length N must be >= 1, got {n_steps}')
    if not policies:
      raise ConfigError('a meta-env needs at least one low-level policy')
    self.env = env
    self.policies = tuple(policies)
    self.n_steps = int(n_steps)
    self.num_actions = len(self.policies)
    self.trace_obs = bool(trace_obs)
    self.trace_info = tuple(trace_info)
    self.meta_info_keys = tuple(getattr(env, 'meta_info_keys', ()))
    low_len = getattr(env, 'episode_length', 1000)
    self.episode_length = int(math.ceil(low_len / self.n_steps))
    key = jax.random.PRNGKey(0)
    states = [jax.eval_shape(p.init, key) for p in self.policies]
    self.share_state = _same_structure(states) if share_state is None else bool(share_state)
    if self.share_state and not _same_structure(states):
      raise ConfigError('share_state needs policies whose states have one structure')
    # Observe only at the meta-step's end when no policy looks at the observations
    # in between (None = whenever possible): N renders become one.
    can = (not self.trace_obs and callable(getattr(env, 'observation', None)) and
           not any(getattr(p, 'uses_obs', True) for p in self.policies))
    if lazy_obs and not can:
      raise ConfigError('lazy_obs needs policies that ignore obs (uses_obs=False), an env '
                        'with observation(state), and trace_obs off')
    self.lazy_obs = can if lazy_obs is None else bool(lazy_obs)
    self._check_obs()

  def _check_obs(self):
    """Each policy must accept the env's observation (shape errors say which)."""
    key = jax.random.PRNGKey(0)
    obs = jax.eval_shape(self.env.reset, key).obs
    for p in self.policies:
      try:
        jax.eval_shape(lambda o, p=p: p.act(p.init(key), o, key), obs)
      except Exception as e:  # noqa: BLE001
        raise ConfigError(
            f'low-level policy {getattr(p, "name", p)!r} cannot act on this env\'s '
            f'observation {tuple(obs.shape)} {obs.dtype}: {e}') from None

  @property
  def observation_size(self):
    return self.env.observation_size

  @property
  def action_size(self) -> int:
    return 1

  @property
  def backend(self) -> str:
    return self.env.backend

  @property
  def dt(self) -> float:
    return self.env.dt * self.n_steps

  @property
  def policy_names(self) -> tuple[str, ...]:
    return tuple(getattr(p, 'name', f'pi{i + 1}') for i, p in enumerate(self.policies))

  # ------------------------------------------------------------------ brax API
  def _init_pstates(self, key):
    keys = jax.random.split(key, len(self.policies))
    if self.share_state:
      return self.policies[0].init(keys[0])
    return tuple(p.init(k) for p, k in zip(self.policies, keys))

  def _meta_info(self, inner: State, pstates, duration, active, trace) -> dict:
    keys = ('xy', 'progress', 'region', 'success', 'collision', 'fault',
            'end_bootstraps') + self.meta_info_keys
    info = {k: inner.info[k] for k in keys if k in inner.info}
    info.update(pstates=pstates, duration=jnp.asarray(duration, jnp.int32),
                active=jnp.asarray(active, jnp.int32), trace=trace)
    return info

  def reset(self, rng: jax.Array) -> State:
    k_env, k_pol, k_run = jax.random.split(rng, 3)
    inner = self.env.reset(k_env)
    pstates = self._init_pstates(k_pol)
    n = self.n_steps
    trace = {'xy': jnp.broadcast_to(inner.info['xy'], (n, 2)).astype(jnp.float32),
             'region': jnp.full((n,), -1, jnp.int32), 'alive': jnp.zeros((n,), jnp.float32)}
    if self.trace_obs:
      trace['obs'] = jnp.broadcast_to(inner.obs, (n,) + inner.obs.shape)
    if self.trace_info:
      trace['info'] = {k: jnp.broadcast_to(inner.info[k], (n,) + jnp.shape(inner.info[k]))
                       for k in self.trace_info}
    info = self._meta_info(inner, pstates, 0, -1, trace)
    info['rng'] = k_run
    metrics = dict(inner.metrics)
    return State(inner, inner.obs, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32),
                 metrics, info)

  def _act(self, index, pstates, obs, key):
    """Runs policy `index` (traced int): every branch is computed, one is kept."""
    actions, new_states = [], []
    for i, p in enumerate(self.policies):
      ps = pstates if self.share_state else pstates[i]
      a, ps2 = p.act(ps, obs, key)
      actions.append(jnp.asarray(a))
      new_states.append(ps2)
    action = jnp.stack(actions)[index]
    if self.share_state:
      new = jax.tree.map(lambda *xs: jnp.stack(xs)[index], *new_states)
    else:
      new = tuple(jax.tree.map(lambda n, o, i=i: jnp.where(index == i, n, o), ns, os_)
                  for i, (ns, os_) in enumerate(zip(new_states, pstates)))
    return action, new

  def low_step(self, index, inner: State, pstates, done, key):
    """One low-level step of policy `index` (traced int); nothing moves once `done`.

    Returns (inner, pstates, done, reward, alive): the reward is 0 after done, and
    `alive` (float32) says whether this step counted. `MetaEnv.step` scans it N times;
    `make_n_sweep` calls it once per low-level step.
    """
    a, new_pstates = self._act(index, pstates, inner.obs, key)
    stepped = self.env.step(inner, a)
    if self.lazy_obs:  # the step's observation is dead code: XLA drops the render
      stepped = stepped.replace(obs=inner.obs)
    alive = 1.0 - done
    keep = lambda new, old: jnp.where(done > 0, old, new)  # nothing moves after done
    inner2 = jax.tree.map(keep, stepped, inner)
    pstates2 = jax.tree.map(keep, new_pstates, pstates)
    return inner2, pstates2, jnp.maximum(done, stepped.done), alive * stepped.reward, alive

  def step(self, state: State, action: jax.Array) -> State:
    index = jnp.clip(jnp.asarray(action, jnp.int32), 0, self.num_actions - 1)
    rng, key = jax.random.split(state.info['rng'])

    def body(carry, k):
      inner, pstates, done, ret, duration = carry
      inner2, pstates2, done2, reward, alive = self.low_step(index, inner, pstates, done, k)
      ret = ret + reward
      duration = duration + alive.astype(jnp.int32)
      rec = {'xy': inner2.info['xy'], 'region': inner.info['region'], 'alive': alive}
      if self.trace_obs:
        rec['obs'] = inner.obs  # what the robot saw when it took this step
      if self.trace_info:
        rec['info'] = {k: inner.info[k] for k in self.trace_info}
      return (inner2, pstates2, done2, ret, duration), rec

    carry0 = (state.pipeline_state, state.info['pstates'], jnp.zeros((), jnp.float32),
              jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))
    (inner, pstates, done, ret, duration), trace = jax.lax.scan(
        body, carry0, jax.random.split(key, self.n_steps))
    if self.lazy_obs:
      inner = inner.replace(obs=self.env.observation(inner))
    info = dict(state.info)
    info.update(self._meta_info(inner, pstates, duration, index, trace))
    info['rng'] = rng
    return state.replace(pipeline_state=inner, obs=inner.obs, reward=ret, done=done,
                         metrics=dict(inner.metrics), info=info)


# ---------------------------------------------------------------------- selectors
Selector = Callable[[Any, Mapping[str, Any], jax.Array], jax.Array]


def constant_selector(index: int) -> Selector:
  """Always policy `index`."""
  return lambda obs, info, key: jnp.int32(index)


def region_selector(table: Sequence[int]) -> Selector:
  """The hand-crafted meta-policy: policy `table[region]` from the true region label.

  Outside the course (region -1) it keeps table[0].
  """
  table = jnp.asarray(table, jnp.int32)
  return lambda obs, info, key: table[jnp.maximum(info['region'], 0)]


def threshold_selector(key: str, threshold: float, below: int, above: int) -> Selector:
  """A hand-crafted switch: policy `below` while the scalar `info[key]` < `threshold`,
  else policy `above` (e.g. yield while a moving obstacle is within `threshold` m)."""
  def select(obs, info, k):
    del obs, k
    return jnp.where(info[key] < threshold, below, above).astype(jnp.int32)
  return select


def greedy_selector(q_apply: Callable[[Any, Any], jax.Array], params) -> Selector:
  """A learned meta-policy: argmax of `q_apply(params, obs[None])[0]`."""
  def select(obs, info, key):
    del info, key
    return jnp.argmax(q_apply(params, obs[None])[0]).astype(jnp.int32)
  return select


# ---------------------------------------------------------------------- evaluation
_Z95 = 1.96  # the normal quantile of every 95% interval here (`pool_paired` inverts it)


def _mean_ci95(x: np.ndarray) -> float:
  """Half-width of the normal 95% interval of the mean of `x` (NaN for one sample)."""
  n = len(x)
  return float(_Z95 * x.std(ddof=1) / np.sqrt(n)) if n > 1 else float('nan')


@dataclasses.dataclass(frozen=True)
class EvalResult:
  """Per-episode outcomes of one selector (numpy): return, success, length (low-level
  steps), collision, where the episode ended; and traces of the first `keep_traces`
  episodes."""
  name: str
  returns: np.ndarray
  success: np.ndarray
  length: np.ndarray
  collision: np.ndarray
  end_xy: np.ndarray  # (E, 2) the robot's position when the episode ended
  end_progress: np.ndarray  # (E,) info['progress'] there; NaN for envs without one
  end_active: np.ndarray  # (E,) the policy running when it ended (-1: none ran)
  trace_xy: np.ndarray  # (E, T*N, 2)
  trace_active: np.ndarray  # (E, T*N) policy index, -1 after the episode ended
  trace_region: np.ndarray  # (E, T*N)

  def summary(self, first: int | None = None) -> dict[str, float]:
    r = self.returns[:first] if first else self.returns
    s = self.success[:first] if first else self.success
    n = len(r)
    # 95% confidence intervals: normal for the mean return, Wilson for success.
    half = _mean_ci95(r)
    # In float64: a float32 rate of 1 gave an upper bound of 0.99999994, below the rate.
    p = float(np.mean(s, dtype=np.float64))
    z = _Z95
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    width = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    ok = s > 0
    prog = self.end_progress[:first] if first else self.end_progress
    # Where the return comes from: the paper's reward pays per step driven, so a long
    # failed episode can score near a success; these split it (None: no such episode,
    # or an env without progress).
    return {'episodes': n, 'return_mean': float(r.mean()), 'return_ci95': float(half),
            'success_rate': p, 'success_ci95_lo': float(np.clip(centre - width, 0.0, p)),
            'success_ci95_hi': float(np.clip(centre + width, p, 1.0)),
            'length_mean': float((self.length[:first] if first else self.length).mean()),
            'return_mean_success': float(r[ok].mean()) if ok.any() else None,
            'return_mean_failure': float(r[~ok].mean()) if (~ok).any() else None,
            'progress_mean': float(np.mean(prog)) if np.isfinite(prog).all() else None}


def make_evaluator(meta_env: MetaEnv, selectors: Mapping[str, Selector], num_episodes: int,
                   max_meta_steps: int | None = None, keep_traces: int = 4, mesh=None,
                   layouts: bool = False):
  """Builds one jitted function `run(key) -> {name: arrays}` over all selectors.

  Every selector plays `num_episodes` fresh episodes (vmapped) of at most
  `max_meta_steps` meta-steps (default: the meta-env's episode length). The episodes
  are split over the devices of `mesh` (default: every device; `shard_map`), episode
  i from key i of `split(key, num_episodes)` whatever the device count. Selectors run
  one after another, so a selector's episodes are the same with or without the others.

  `layouts=True`: `run(key, layout)` plays the episodes on `layout`, the
  `layout_arrays()` of an env of the same course padded alike (the low-level env's
  `use_layout`; e.g. the Turtlebot's with `layout_pad`): one compilation serves every
  such layout, with the same episodes as an env built for that layout.
  """
  if num_episodes < 1:
    raise ConfigError(f'num_episodes must be >= 1, got {num_episodes}')
  if layouts and not hasattr(meta_env.env, 'use_layout'):
    raise ConfigError(f'{type(meta_env.env).__name__} cannot take its layout as data '
                      '(no use_layout)')
  steps = int(max_meta_steps or meta_env.episode_length)
  names = tuple(selectors)
  branches = [lambda o, i, k, f=selectors[n]: jnp.asarray(f(o, i, k), jnp.int32) for n in names]

  def select(which, obs, info, key):
    # One compiled episode serves every selector (a switch, not a copy per selector:
    # compile time stays that of one).
    return jax.lax.switch(which, branches, obs, info, key)

  def episode(which, key, layout=None):
    if layout is None:
      return layout_episode(which, key)
    with meta_env.env.use_layout(layout):
      return layout_episode(which, key)

  def layout_episode(which, key):
    k_reset, k_run = jax.random.split(key)
    state = meta_env.reset(k_reset)

    def body(carry, k):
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
      active = jnp.where(tr['alive'] * alive > 0, a, -1)
      carry = (state2, jnp.maximum(done, nxt.done), ret, length, coll, succ)
      return carry, (tr['xy'], active, tr['region'])

    zero = jnp.zeros((), jnp.float32)
    carry, (xy, active, region) = jax.lax.scan(
        body, (state, zero, zero, zero, zero, zero), jax.random.split(k_run, steps))
    final, _, ret, length, coll, succ = carry
    # Nothing moves after done: the final state is where the episode ended, and its
    # `active` the policy of its last meta-step.
    return (ret, succ, length, coll, *_episode_end(final.pipeline_state), final.info['active'],
            xy.reshape(-1, 2), active.reshape(-1), region.reshape(-1))

  combos = [(j,) for j in range(len(names))]
  run = _sharded_episodes(episode, combos, num_episodes, keep_traces, mesh, layouts)

  def evaluate(key, layout=None) -> dict[str, EvalResult]:
    if (layout is None) == layouts:
      raise ConfigError('this evaluator takes a layout (made with layouts=True)' if layouts
                        else 'this evaluator plays its env\'s own layout (layouts=False)')
    raw = run(key, *(() if layout is None else (layout,)))
    return {n: EvalResult(n, *raw[j]) for j, n in enumerate(names)}

  evaluate.jitted = run.jitted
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
  low_len = int(getattr(meta_env.env, 'episode_length', 1000))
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


def _sharded_episodes(episode, combos, num_episodes, keep_traces, mesh, layouts=False):
  """`run(key)` -> per combo a tuple of numpy arrays (the `_PER_EPISODE` outcomes:
  (E, ...); traces: (keep_traces, T, ...)) of `episode(*combo, key_i)` over
  episodes i (`layouts`: `run(key, layout)` of `episode(*combo, key_i, layout)`,
  the layout pytree on every device), in one jitted call with the episodes split
  over the devices of `mesh` (default: every device; `shard_map`). Episode i gets key i of
  `split(key, num_episodes)` whatever the device count; every combo plays the same keys.
  The combos run one after another, each as one batch of its episodes, so a combo's
  outcomes are the same whichever other combos share the call (a batch of another size
  rounds `mjx.step` differently, and physics episodes from one key would part); they
  repeat for the same episode count and device count.
  """
  from jax.sharding import NamedSharding, PartitionSpec as P
  from mjxnav import distributed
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
      res = jax.vmap(lambda k: episode(*combo, k, *layout))(keys)
      return tuple(res[:_PER_EPISODE]) + tuple(x[:kt] for x in res[_PER_EPISODE:])

    res = jax.lax.map(combo_rows, columns)
    return [tuple(x[c] for x in res) for c in range(len(combos))]

  sharded = distributed.shard_map(
      shard, mesh, in_specs=(P(distributed.AXIS), P()) if layouts else P(distributed.AXIS),
      out_specs=P(distributed.AXIS))

  # Results are gathered onto every device (every process can read them).
  @functools.partial(jax.jit, out_shardings=NamedSharding(mesh, P()))
  def jitted(key, *layout):
    keys = jax.random.split(key, num_episodes)
    pad = jnp.zeros((padded - num_episodes,) + keys.shape[1:], keys.dtype)
    out = sharded(jnp.concatenate([keys, pad]), *layout)
    # Traces: no padding episode among them when keep_traces > num_episodes.
    return [tuple(x[:num_episodes] for x in v[:_PER_EPISODE])
            + tuple(x[:min(keep_traces, num_episodes)] for x in v[_PER_EPISODE:]) for v in out]

  def run(key, *layout):
    return [tuple(np.asarray(x) for x in v) for v in jax.device_get(jitted(key, *layout))]

  run.jitted = jitted
  return run


def format_table(results: Mapping[str, EvalResult], first: int | None = 10,
                 fmt: str = 'markdown') -> str:
  """The paper's table: average cumulative reward and success, over the first
  `first` episodes (the paper's 10) and over all episodes with 95% intervals."""
  rows = []
  for name, r in results.items():
    a = r.summary(first)
    b = r.summary()
    rows.append((name, a['return_mean'], 100 * a['success_rate'], b['episodes'],
                 b['return_mean'], b['return_ci95'], 100 * b['success_rate'],
                 100 * b['success_ci95_lo'], 100 * b['success_ci95_hi']))
  head = (f'| policy | reward ({first or "all"} ep.) | success ({first or "all"} ep.) | '
          'episodes | reward (all, 95% CI) | success (all, 95% CI) |')
  lines = [head, '|' + '---|' * 6]
  for n, r10, s10, e, r, rci, s, slo, shi in rows:
    lines.append(f'| {n} | {r10:.1f} | {s10:.0f}% | {e} | {r:.1f} ± {rci:.1f} | '
                 f'{s:.1f}% [{slo:.1f}, {shi:.1f}] |')
  return '\n'.join(lines)


def paired_difference(a: EvalResult, b: EvalResult) -> dict[str, float]:
  """`a` minus `b`, episode by episode: both must have played the same episodes (the
  rows of one `make_evaluator` call, or of calls with the same key, episode count,
  env and devices). Normal 95% intervals of the mean per-episode difference, which is
  tighter than comparing the two rows' own intervals when episodes correlate.

  Returns return_diff, return_diff_ci95, success_diff (a fraction) and its ci95, and
  the discordant episodes: only_a (a succeeded, b did not) and only_b.
  """
  if a.returns.shape != b.returns.shape:
    raise ConfigError(f'paired rows need the same episodes: {a.name} has '
                      f'{len(a.returns)}, {b.name} {len(b.returns)}')
  dr = a.returns.astype(np.float64) - b.returns
  sa, sb = a.success > 0, b.success > 0
  ds = sa.astype(np.float64) - sb
  return {'episodes': len(dr), 'return_diff': float(dr.mean()), 'return_diff_ci95': _mean_ci95(dr),
          'success_diff': float(ds.mean()), 'success_diff_ci95': _mean_ci95(ds),
          'only_a': int((sa & ~sb).sum()), 'only_b': int((sb & ~sa).sum())}


def pool_paired(diffs: Sequence[Mapping[str, float]]) -> dict[str, float]:
  """`paired_difference` over the episodes of several disjoint sets together, from each
  set's own summary (e.g. layouts evaluated in separate runs, whose episodes were not
  kept): a set's mean, 95% half-width and count fix the sum and the sum of squares of
  its per-episode differences, so the result equals `paired_difference` of the
  concatenated episodes (to rounding). Each set needs two or more episodes."""
  if not diffs:
    raise ConfigError('pool_paired needs at least one set of paired differences')
  n = np.array([d['episodes'] for d in diffs], np.float64)
  if n.min() < 2:
    raise ConfigError(f'pool_paired needs two or more episodes a set, got {n.astype(int).tolist()}')
  out: dict[str, float] = {'episodes': int(n.sum())}
  for what in ('return_diff', 'success_diff'):
    mean = np.array([d[what] for d in diffs], np.float64)
    sd = np.array([d[f'{what}_ci95'] for d in diffs], np.float64) * np.sqrt(n) / _Z95
    squares = ((n - 1) * sd ** 2 + n * mean ** 2).sum()
    pooled_mean = (n * mean).sum() / n.sum()
    var = max((squares - n.sum() * pooled_mean ** 2) / (n.sum() - 1), 0.0)
    out[what] = float(pooled_mean)
    out[f'{what}_ci95'] = float(_Z95 * np.sqrt(var / n.sum()))
  out['only_a'] = int(sum(d['only_a'] for d in diffs))
  out['only_b'] = int(sum(d['only_b'] for d in diffs))
  return out


def concat_results(results: Sequence[EvalResult]) -> EvalResult:
  """The episodes of several `EvalResult`s of one selector as one (e.g. one row pooled
  over layouts); the first one's name."""
  if not results:
    raise ConfigError('concat_results needs at least one result')
  fields = [f.name for f in dataclasses.fields(EvalResult) if f.name != 'name']
  return EvalResult(results[0].name, **{f: np.concatenate([getattr(r, f) for r in results])
                                        for f in fields})


def paired_against(results: Mapping[str, EvalResult], reference: str) -> dict[str, dict]:
  """{name: paired_difference(results[reference], row)} for every other row; {} when
  `reference` is not among the rows or is the only one."""
  if reference not in results:
    return {}
  return {name: paired_difference(results[reference], r)
          for name, r in results.items() if name != reference}


def format_paired(results: Mapping[str, EvalResult], reference: str) -> str:
  """`paired_difference` of row `reference` against every other row, as markdown."""
  lines = [f'{reference}, minus each other row, episode by episode (95% CI):', '',
           '| against | reward difference | success difference (points) | '
           'only this row succeeds / only the other |', '|---|---|---|---|']
  for name, d in paired_against(results, reference).items():
    lines.append(f'| {name} | {d["return_diff"]:+.1f} ± {d["return_diff_ci95"]:.1f} | '
                 f'{100 * d["success_diff"]:+.1f} ± {100 * d["success_diff_ci95"]:.1f} | '
                 f'{d["only_a"]} / {d["only_b"]} |')
  return '\n'.join(lines)


# ---------------------------------------------------------------------- building
def resolve_run_dir(path: str) -> str:
  """`path`, or if it does not exist from the working directory but does from the
  repo root, that one: run directories are stored as given (meta_env.json keeps
  'mjxnav/assets/turtlebot/pi1'), so the shipped policies load from anywhere."""
  from pathlib import Path
  root = Path(__file__).resolve().parent.parent
  return str(root / path) if not Path(path).exists() and (root / path).exists() else path


def load_low_level(spec: str, env, name: str | None = None) -> LowLevelPolicy:
  """A low-level policy from a command-line spec.

  `spec` is either a name the env offers (`env.named_policies()`, e.g. the hexapod's
  gaits 'fast' and 'high') or a DQN run directory (greedy policy, checked against the
  env's observation shape and action count).
  """
  named = env.named_policies() if hasattr(env, 'named_policies') else {}
  if spec in named:
    return named[spec]
  from pathlib import Path
  from mjxnav import runner
  from mjxnav.errors import CheckpointError
  spec = resolve_run_dir(spec)
  if not Path(spec).exists():
    known = f'; this env offers {", ".join(named)}' if named else ''
    raise CheckpointError(f'low-level policy {spec!r} is neither a policy name nor a '
                          f'run directory{known}')
  params, meta = runner.load_policy(spec)
  runner.check_compatible(meta, env)
  return runner.greedy_policy(params, meta, name or Path(spec).name)


def build_meta_env(env_name: str, low: Sequence[str], n_steps: int,
                   env_kwargs: Mapping[str, Any] | None = None,
                   names: Sequence[str] | None = None,
                   loaded: Mapping[str, LowLevelPolicy] | None = None) -> MetaEnv:
  """`MetaEnv` over the registered env `env_name` with low-level policies `low` (see
  `load_low_level`; a run directory in `loaded` takes that policy instead of reading
  its checkpoint again). The result carries `name` and `spec` (for checkpoints)."""
  from mjxnav import envs
  env = envs.make(env_name, **dict(env_kwargs or {}))
  names = list(names) if names else [f'pi{i + 1}' for i in range(len(low))]
  named = env.named_policies() if hasattr(env, 'named_policies') else {}
  loaded = {s: p for s, p in (loaded or {}).items() if s not in named}
  policies = [loaded[s] if s in loaded else load_low_level(s, env, n) for s, n in zip(low, names)]
  meta = MetaEnv(env, policies, n_steps)
  meta.name = f'meta:{env_name}'
  meta.spec = {'env': env_name, 'low': list(low), 'names': names, 'n_steps': int(n_steps),
               'env_kwargs': dict(env_kwargs or {})}
  return meta


def rebuild_meta_env(meta: MetaEnv, env_kwargs: Mapping[str, Any]) -> MetaEnv:
  """`build_meta_env`'s meta-env again with env options `env_kwargs` on top of its
  own (e.g. an evaluation env's `random_start_fraction=0`), reusing its loaded DQN
  policies (checkpoints are tens of MB; a policy is the same on any env of its obs
  shape, checked) and taking named ones (gaits) from the new env."""
  spec = meta.spec
  out = build_meta_env(spec['env'], spec['low'], meta.n_steps,
                       {**spec['env_kwargs'], **dict(env_kwargs)}, spec['names'],
                       loaded=dict(zip(spec['low'], meta.policies)))

  def seen(m):  # num_actions None: continuous (the hexapod's joint targets)
    obs = jax.eval_shape(m.env.reset, jax.random.PRNGKey(0)).obs
    return obs.shape, obs.dtype, getattr(m.env, 'num_actions', None)

  # The meta-policy reads these observations too: checked whatever the low-level kind.
  have, want = seen(out), seen(meta)
  if have != want:
    raise ConfigError(f'env options {dict(env_kwargs)} change the observation '
                      f'({want[0]} {want[1]} -> {have[0]} {have[1]}) or the '
                      'action count, which the policies were trained on')
  return out
