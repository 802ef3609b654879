"""Sequencing behaviours: the low-level policy protocol and the meta-env.

A meta-policy picks one of n low-level policies from the camera image and runs it for
N low-level steps, then picks again (the paper's Fig. 3). Here that is an env:

    meta = MetaEnv(env, [pi1, pi2], n_steps=N)
    state = meta.reset(key)                  # obs: the low-level env's observation
    state = meta.step(state, jnp.int32(1))   # runs pi2 for up to N steps: one lax.scan

`MetaEnv` has the same brax interface as the envs, so the learners train on it
unchanged and brax wrappers apply. Its reward is the sum of the N low-level rewards;
it stops accumulating once the low-level episode ends inside the scan;
`info['duration']` holds the number of low-level steps actually run (for the SMDP
discount gamma**duration) and `info['trace']` where each low-level step happened and
which policy ran it (for policy-activation maps).

A meta-policy is a `Selector`, (obs, info, key) -> policy index: the learned one is
`greedy_selector` (a Q-network's argmax); the hand-crafted ones are in
`mjxnav.baselines`, and `mjxnav.evaluation` runs them side by side.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, ClassVar, Mapping, Protocol, Sequence, runtime_checkable

import jax
import jax.numpy as jnp

from mjxnav.config import Validated, field
from mjxnav.envs.base import NavEnv, State, observation_spec
from mjxnav.errors import ConfigError

PolicyState = Any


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

class MetaEnv(NavEnv):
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
    self.meta_info_keys = tuple(env.meta_info_keys)
    low_len = env.episode_length
    self.episode_length = int(math.ceil(low_len / self.n_steps))
    key = jax.random.PRNGKey(0)
    states = [jax.eval_shape(p.init, key) for p in self.policies]
    self.share_state = _same_structure(states) if share_state is None else bool(share_state)
    if self.share_state and not _same_structure(states):
      raise ConfigError('share_state needs policies whose states have one structure')
    # Observe only at the meta-step's end when no policy looks at the observations
    # in between (None = whenever possible): N renders become one.
    can = (not self.trace_obs and env.observes_lazily and
           not any(getattr(p, 'uses_obs', True) for p in self.policies))
    if lazy_obs and not can:
      raise ConfigError('lazy_obs needs policies that ignore obs (uses_obs=False), an env '
                        'with observation(state), and trace_obs off')
    self.lazy_obs = can if lazy_obs is None else bool(lazy_obs)
    self._check_obs()

  def _check_obs(self):
    """Each policy must accept the env's observation (shape errors say which)."""
    key = jax.random.PRNGKey(0)
    obs = observation_spec(self.env)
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

def greedy_selector(q_apply: Callable[[Any, Any], jax.Array], params) -> Selector:
  """A learned meta-policy: argmax of `q_apply(params, obs[None])[0]`."""
  def select(obs, info, key):
    del info, key
    return jnp.argmax(q_apply(params, obs[None])[0]).astype(jnp.int32)
  return select


@dataclasses.dataclass(frozen=True)
class MetaSpec(Validated):
  """What a meta-env is made of, as data (a train-meta run's meta_env.json).

  Attributes:
    env: the registered env name; env_kwargs: its options.
    low: the low-level policies: names the env's robot has (`baselines.named_policies`)
      or run directories of trained policies.
    names: how the table and maps call them (default pi1, pi2, ...).
    n_steps: N, low-level steps per meta-step.
    eval_env_kwargs: env options on top of `env_kwargs` for the periodic evaluations of
      a meta-policy's training (which pick its best checkpoint).
  """
  env: str
  low: tuple[str, ...] = field((), min_len=1)
  n_steps: int = field(10, ge=1)
  names: tuple[str, ...] = ()
  env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  eval_env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)

  def _check(self):
    if self.names and len(self.names) != len(self.low):
      raise ConfigError(f'MetaSpec.names must name each of the {len(self.low)} low-level '
                        f'policies, got {self.names!r}')

  @property
  def policy_names(self) -> tuple[str, ...]:
    return self.names or tuple(f'pi{i + 1}' for i in range(len(self.low)))

  def to_json(self) -> dict:
    return {'env': self.env, 'low': list(self.low), 'names': list(self.policy_names),
            'n_steps': self.n_steps, 'env_kwargs': dict(self.env_kwargs),
            'eval_env_kwargs': dict(self.eval_env_kwargs)}

  @classmethod
  def from_json(cls, data: Mapping[str, Any]) -> 'MetaSpec':
    return cls(env=data['env'], low=tuple(data['low']), n_steps=int(data['n_steps']),
               names=tuple(data.get('names') or ()), env_kwargs=dict(data.get('env_kwargs') or {}),
               eval_env_kwargs=dict(data.get('eval_env_kwargs') or {}))
