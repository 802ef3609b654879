"""What both learners share: the training state, the `Trainer`, env checks, per-env
row bookkeeping on several devices, episode statistics and the jitted, sharded shell.

A learner (`double_dqn.make`, `pqn.make`) supplies `init_one(key, shard)` and
`iteration(ts, _)`, which run per device inside `shard_map`; `build` scans the
iterations into chunks, vmaps seeds, lays the state out over the mesh and jits.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import NamedSharding, PartitionSpec as P

from mjxnav import distributed
from mjxnav.distributed import AXIS
from mjxnav.dqn.config import DEFAULT_EPISODE_LENGTH, DQNConfig
from mjxnav.dqn.evaluate import info_or_zero, make_evaluate
from mjxnav.dqn.network import QNetwork, epsilon_greedy, make_network, make_optimizer, tree_norm
from mjxnav.envs.wrappers import EpisodeWrapper, refresh_starts, wrap_for_training
from mjxnav.errors import ConfigError


@flax.struct.dataclass
class TrainState:
  """Everything `run_chunk` carries (one seed; a leading seed axis if num_seeds > 1).

  Counters are int32 scalars: `iteration` (env steps = iteration x
  `DQNConfig.steps_per_iteration`), `updates` (gradient updates), `last_sync`
  (`updates` at the last target sync), `fill` (iterations added to the buffer since it
  was (re)started: learning starts when fill >= the burn-in iterations), `episodes`
  (finished training episodes). PQN keeps no target and no buffer: `target_params` and
  `buffer_state` are None there, `last_sync` and `fill` stay 0.
  """
  params: Any
  target_params: Any
  opt_state: Any
  buffer_state: Any
  env_state: Any
  key: jax.Array
  iteration: jax.Array
  updates: jax.Array
  last_sync: jax.Array
  fill: jax.Array
  episodes: jax.Array


# What a checkpoint holds of a TrainState: the learner always, the envs and the replay
# only with `save_replay` (they are large; without them a resume restarts the envs).
STATE_FIELDS = ('params', 'target_params', 'opt_state', 'key', 'iteration', 'updates',
                'last_sync', 'fill', 'episodes')
REPLAY_FIELDS = ('buffer_state', 'env_state')


@dataclasses.dataclass(frozen=True)
class Trainer:
  """What `make_train` builds. Call `init`, then `run_chunk` repeatedly.

  Attributes:
    config: the `DQNConfig`.
    env: the raw env; `train_env` = `wrap_for_training(env, episode_length)`;
      `eval_env` = EpisodeWrapper only (no auto-reset).
    network: the `QNetwork`; `apply(params, obs) -> q`.
    obs_shape, obs_dtype, num_actions: the env's.
    episode_length: the resolved time limit.
    replay_size, start_iterations: DQN: the buffer's size and the iterations of burn-in
      before learning (PQN: 0 and 0).
    buffer: DQN: the flashbax buffer of ONE device (num_envs / n rows, batch_size / n
      samples); PQN: None.
    mesh, num_devices: the device mesh (axis `distributed.AXIS`) and its size n.
    state_sharding: a `TrainState` of `NamedSharding`s: `env_state` and
      `buffer_state.experience` split on the env axis, every other leaf replicated.
    init: jitted `(key) -> TrainState` (laid out as `state_sharding`).
    run_chunk: jitted, donating `(ts) -> (ts, metrics)`; metrics is a dict of float32
      scalars (per seed): means over the chunk's learning iterations (loss,
      grad_norm, q_mean, td_abs, valid_frac) and statistics of the training episodes
      that ended in the chunk.
    evaluate: jitted `(params, key, num_episodes) -> metrics` (num_episodes static):
      greedy episodes from fresh resets; float32 return_mean, return_std,
      success_rate, length_mean, collision_rate, fault_rate (per seed).
    policy_q: jitted `(params, obs) -> q` (batched obs).
    parts: for profiles (one seed): jitted 'act' `(ts) -> (ts, data)` (the acting half
      of `iterations_per_chunk` iterations: DQN a step and a replay add, PQN a rollout
      and its targets) and 'learn' `(ts, data) -> ts` (their gradient steps, on `data`).
  """
  config: DQNConfig
  env: Any
  train_env: Any
  eval_env: Any
  network: QNetwork
  optimizer: optax.GradientTransformation
  buffer: Any
  obs_shape: tuple[int, ...]
  obs_dtype: np.dtype
  num_actions: int
  replay_size: int
  episode_length: int
  start_iterations: int
  mesh: Any
  num_devices: int
  state_sharding: Any
  init: Callable
  run_chunk: Callable
  evaluate: Callable
  policy_q: Callable
  parts: dict = dataclasses.field(default_factory=dict)

  def env_steps(self, ts: TrainState) -> int:
    """Env steps so far (per seed), as a Python int (no int32 overflow)."""
    it = np.asarray(jax.device_get(ts.iteration)).reshape(-1)[0]
    return int(it) * self.config.steps_per_iteration


@dataclasses.dataclass(frozen=True)
class Setup:
  """What a learner is built from: the checked env, network and device layout."""
  config: DQNConfig
  env: Any
  train_env: Any
  eval_env: Any
  network: QNetwork
  optimizer: optax.GradientTransformation
  num_actions: int
  obs_shape: tuple[int, ...]
  obs_dtype: np.dtype
  episode_length: int
  mesh: Any
  num_devices: int

  @property
  def envs_per_device(self) -> int:
    return self.config.num_envs // self.num_devices

  def my_rows(self, x: jax.Array, shard) -> jax.Array:
    """Rows [d E/n, (d+1) E/n) of `x` (E, ...): per-env draws are made for all E envs
    from the replicated key and each device keeps its own, so they do not depend on n."""
    if self.num_devices == 1:
      return x
    return jax.lax.dynamic_slice_in_dim(x, shard * self.envs_per_device,
                                        self.envs_per_device, axis=0)

  def reset_envs(self, key: jax.Array, shard) -> Any:
    """This device's envs, reset from `split(key, num_envs)`."""
    keys = self.my_rows(jax.random.split(key, self.config.num_envs), shard)
    return jax.vmap(self.train_env.reset)(keys)

  def refresh(self, env_state, key: jax.Array, shard):
    """`env_state` whose episodes that start from now on start from fresh resets
    (`DQNConfig.fresh_starts`; see `wrappers.refresh_starts`)."""
    if not self.config.fresh_starts:
      return env_state
    return refresh_starts(env_state, self.reset_envs(key, shard))

  def init_params(self, key: jax.Array):
    return self.network.init(key, jnp.zeros((1,) + self.obs_shape, self.obs_dtype))


def setup(env, config: DQNConfig, mesh=None, eval_env=None) -> Setup:
  """Checks `env` (raw, unbatched, discrete) against `config` and builds the network,
  optimizer, training and evaluation envs and device mesh (see `make_train`)."""
  cfg = config
  if not isinstance(cfg, DQNConfig):
    raise ConfigError(f'config must be a DQNConfig, got {type(cfg).__name__}')
  num_actions = getattr(env, 'num_actions', None)
  if not isinstance(num_actions, (int, np.integer)) or num_actions < 1:
    raise ConfigError(f'the env must expose a positive int `num_actions` (discrete '
                      f'actions); got {num_actions!r}')
  num_actions = int(num_actions)
  raw_spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  if 'reset_step' in raw_spec.info:
    raise ConfigError('make_train wraps the env itself (wrap_for_training); pass the '
                      'unwrapped env')
  if cfg.discount_mode == 'smdp' and 'duration' not in raw_spec.info:
    raise ConfigError("discount_mode='smdp' needs an env that puts info['duration'] "
                      "(a meta-env); use discount_mode='step'")
  obs_shape = tuple(raw_spec.obs.shape)
  obs_dtype = np.dtype(raw_spec.obs.dtype)
  if cfg.augment_hflip and (len(cfg.augment_hflip) != num_actions or len(obs_shape) not in (2, 3)):
    raise ConfigError(
        f'augment_hflip mirrors images and maps each of the {num_actions} actions: it needs '
        f'{num_actions} entries (got {len(cfg.augment_hflip)}) and image obs (H, W[, C]) '
        f'(got obs of shape {obs_shape})')
  network = make_network(cfg, num_actions, len(obs_shape))
  episode_length = cfg.episode_length or int(getattr(env, 'episode_length', 0) or 0) \
      or DEFAULT_EPISODE_LENGTH
  if eval_env is not None:
    eval_spec = jax.eval_shape(eval_env.reset, jax.random.PRNGKey(0))
    if (getattr(eval_env, 'num_actions', None) != num_actions
        or eval_spec.obs.shape != raw_spec.obs.shape or eval_spec.obs.dtype != raw_spec.obs.dtype):
      raise ConfigError(
          f'eval_env must match the training env: {num_actions} actions and obs '
          f'{raw_spec.obs.dtype}{tuple(raw_spec.obs.shape)}; it has '
          f'{getattr(eval_env, "num_actions", None)} and '
          f'{eval_spec.obs.dtype}{tuple(eval_spec.obs.shape)}')
  mesh = mesh if mesh is not None else distributed.make_mesh()
  if tuple(mesh.axis_names) != (AXIS,):
    raise ConfigError(f'the mesh must have the one axis {AXIS!r} '
                      f'(mjxnav.distributed.make_mesh), got axes {mesh.axis_names}')
  n_dev = distributed.shard_count(mesh)
  cfg.check_devices(n_dev)
  return Setup(
      config=cfg, env=env, train_env=wrap_for_training(env, episode_length),
      eval_env=EpisodeWrapper(env if eval_env is None else eval_env, episode_length,
                              action_repeat=1),
      network=network, optimizer=make_optimizer(cfg), num_actions=num_actions,
      obs_shape=obs_shape, obs_dtype=obs_dtype, episode_length=episode_length, mesh=mesh,
      num_devices=n_dev)


def psum(x):
  return jax.lax.psum(x, AXIS)


def episode_stats(nxt, item: dict) -> dict:
  """Sums over the envs of every device of the episodes that ended in step `nxt`."""
  done = nxt.done.astype(jnp.float32)
  em = nxt.info['episode_metrics']
  return psum({
      'episodes': done.sum(),
      'return_sum': jnp.sum(done * em['sum_reward']),
      'length_sum': jnp.sum(done * em['length']),
      'success_sum': jnp.sum(done * info_or_zero(nxt, 'success')),
      'collision_sum': jnp.sum(done * info_or_zero(nxt, 'collision')),
      'faults': item['fault'].sum(),
  })


def acting_q_mean(q: jax.Array) -> jax.Array:
  """The mean over every device's envs of max_a Q (non-finite entries as 0)."""
  return jax.lax.pmean(jnp.mean(jnp.where(jnp.isfinite(q), q, 0.0).max(-1)), AXIS)


LEARN_METRICS = ('loss', 'grad_norm', 'q_mean', 'td_abs', 'valid_frac')


def summarize_chunk(cfg: DQNConfig, ts: TrainState, m: dict) -> dict:
  """The chunk's metrics from its iterations' (`m`: leading iteration axis): learning
  metrics averaged over learning iterations, episode statistics over the episodes that
  ended in the chunk (NaN when none did)."""
  nlearn = m['learning'].sum()
  eps_ = m['episodes'].sum()
  out = {k: jnp.sum(m[k] * m['learning']) / jnp.maximum(nlearn, 1.0) for k in LEARN_METRICS}
  safe = jnp.maximum(eps_, 1.0)
  nan = jnp.float32(jnp.nan)
  out.update({
      'episodes': eps_,
      'return_mean': jnp.where(eps_ > 0, m['return_sum'].sum() / safe, nan),
      'length_mean': jnp.where(eps_ > 0, m['length_sum'].sum() / safe, nan),
      'success_rate': jnp.where(eps_ > 0, m['success_sum'].sum() / safe, nan),
      'collision_rate': jnp.where(eps_ > 0, m['collision_sum'].sum() / safe, nan),
      'faults': m['faults'].sum(),
      'learning_frac': m['learning'].mean(),
      'epsilon': m['epsilon'][-1],
      'q_acting': m['q_acting'].mean(),
      'env_steps': ts.iteration.astype(jnp.float32) * cfg.steps_per_iteration,
      'updates': ts.updates.astype(jnp.float32),
  })
  return jax.tree.map(lambda x: x.astype(jnp.float32), out)


def build(s: Setup, init_one: Callable, iteration: Callable, *, buffer=None,
          replay_size: int = 0, start_iterations: int = 0, parts: dict | None = None,
          data_spec=P()) -> Trainer:
  """The `Trainer` of a learner: `init_one(key, shard) -> TrainState` and
  `iteration(ts, _) -> (ts, metrics)` run per device (inside `shard_map`), as do
  `parts` ('act' and 'learn', see `Trainer.parts`; `data_spec`: how the data between
  them is laid out over the devices)."""
  cfg = s.config

  def chunk_one(ts: TrainState):
    k_fresh, k_loop = jax.random.split(ts.key)
    if cfg.fresh_starts:  # (an extra split only when on: other runs stay as they were)
      ts = ts.replace(env_state=s.refresh(ts.env_state, k_fresh, jax.lax.axis_index(AXIS)),
                      key=k_loop)
    ts, m = jax.lax.scan(iteration, ts, None, length=cfg.iterations_per_chunk)
    return ts, summarize_chunk(cfg, ts, m)

  evaluate_one = make_evaluate(s.eval_env, s.network.apply, s.episode_length, s.mesh)
  S = cfg.num_seeds
  if S == 1:
    init_fn, chunk_fn, eval_fn = init_one, chunk_one, evaluate_one
  else:
    init_fn = lambda key, shard: jax.vmap(lambda k: init_one(k, shard))(jax.random.split(key, S))
    chunk_fn = jax.vmap(chunk_one)
    eval_fn = lambda params, key, num_episodes: jax.vmap(
        lambda p: evaluate_one(p, key, num_episodes))(params)

  # The layout: env rows split over devices (axis 1 under a seed axis), rest replicated.
  abstract = jax.eval_shape(lambda k: init_fn(k, 0), jax.random.PRNGKey(0))
  lead = (None,) if S > 1 else ()

  def spec(path, _):
    names = [getattr(p, 'name', None) for p in path[:2]]
    rows = names[0] == 'env_state' or names == ['buffer_state', 'experience']
    return P(*lead, AXIS) if rows else P()

  specs = jax.tree_util.tree_map_with_path(spec, abstract)
  state_sharding = jax.tree.map(lambda p: NamedSharding(s.mesh, p), specs)
  init_sharded = distributed.shard_map(lambda k: init_fn(k, jax.lax.axis_index(AXIS)),
                                       s.mesh, in_specs=P(), out_specs=specs)
  chunk_sharded = distributed.shard_map(chunk_fn, s.mesh, in_specs=(specs,),
                                        out_specs=(specs, P()))
  profile = {}
  if parts and S == 1:
    # Each part runs `iterations_per_chunk` times in one call, as the iterations of a
    # chunk do: its time per call compares with a chunk's, free of dispatch overheads.
    R = cfg.iterations_per_chunk

    def acts(ts):
      ts, data = parts['act'](ts)
      return jax.lax.fori_loop(1, R, lambda _, c: parts['act'](c[0]), (ts, data))

    def learns(ts, data):
      return jax.lax.fori_loop(0, R, lambda _, t: parts['learn'](t, data), ts)

    profile['act'] = jax.jit(distributed.shard_map(acts, s.mesh, in_specs=(specs,),
                                                   out_specs=(specs, data_spec)))
    profile['learn'] = jax.jit(distributed.shard_map(learns, s.mesh,
                                                     in_specs=(specs, data_spec), out_specs=specs))
  return Trainer(
      config=cfg, env=s.env, train_env=s.train_env, eval_env=s.eval_env, network=s.network,
      optimizer=s.optimizer, buffer=buffer, obs_shape=s.obs_shape, obs_dtype=s.obs_dtype,
      num_actions=s.num_actions, replay_size=replay_size, episode_length=s.episode_length,
      start_iterations=start_iterations, mesh=s.mesh, num_devices=s.num_devices,
      state_sharding=state_sharding,
      init=jax.jit(init_sharded),
      run_chunk=jax.jit(chunk_sharded, donate_argnums=0),
      evaluate=jax.jit(eval_fn, static_argnums=2),
      policy_q=jax.jit(s.network.apply), parts=profile)


def explore(s: Setup, q: jax.Array, eps: jax.Array, k_explore: jax.Array, k_rand: jax.Array,
            shard) -> jax.Array:
  """Epsilon-greedy int32 actions (E/n,) of this device's envs from Q (E/n, A): the
  coin flips and random actions are drawn for all E envs, each device keeps its rows."""
  E = s.config.num_envs
  u = s.my_rows(jax.random.uniform(k_explore, (E,)), shard)
  rand = s.my_rows(jax.random.randint(k_rand, (E,), 0, s.num_actions, dtype=jnp.int32), shard)
  return epsilon_greedy(q, eps, u, rand)


def gradient_step(s: Setup, params, opt_state, loss_fn: Callable, *args):
  """One clipped Adam step on `loss_fn(params, *args) -> (loss, aux)`.

  `loss_fn` gives this device's share of the global-batch loss; the gradients are
  summed over devices, so every device applies the same step and the params stay
  replicated. Returns (params, opt_state, metrics: loss, grad_norm and aux).
  """
  (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
  grads, loss, aux = psum((grads, loss, aux))
  upd, opt_state = s.optimizer.update(grads, opt_state, params)
  return (optax.apply_updates(params, upd), opt_state,
          {'loss': loss, 'grad_norm': tree_norm(grads), **aux})


def in_reward_units(cfg: DQNConfig, m: dict) -> dict:
  """Q-value metrics divided back by `reward_scale` (the TD targets are scaled)."""
  return {**m, 'q_mean': m['q_mean'] / cfg.reward_scale, 'td_abs': m['td_abs'] / cfg.reward_scale}
