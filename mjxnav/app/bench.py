"""Benchmarks: `mjxnav bench` (and `experiments/` scripts) call these.

Each section times one jitted function on a batch of `num_envs` envs, in the same
process and scene, so ratios between sections are meaningful:

  physics  vmapped `mjx.step` x n_substeps of the robot in its course (the ceiling)
  env      the env's step with its observation (physics + camera), ratio to physics
  render   the renderer alone (RGB, and depth only: what `mjx.ray` computes), and
           vmapped per-pixel `mjx.ray` on the same rays
  train    training throughput of each learner (`learner_configs`: the reproduction's
           settings), env-steps/s end to end, ratio to the env step of the same run
  profile  where a training iteration's time goes, per learner: acting (the Q-net on
           every env, the env step, DQN's replay add / PQN's targets) and learning
           (DQN's replay sampling and updates / PQN's gradient steps), in microseconds
           per env step and as shares of the whole iteration
  meta     the meta-step (N low-level steps with policy inference), env-steps/s

Timing: compile (first call, reported), one warm-up call, then `repeats` timed calls
of a `lax.scan` over `scan_steps` steps each, `block_until_ready`, median reported.
Peak device memory comes from the device's allocator where it reports one (GPU).
"""

from __future__ import annotations

import dataclasses
import json
import platform
import statistics
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp

from mjxnav import config as config_lib
from mjxnav import dqn, envs, hier
from mjxnav._mjx import mjx
from mjxnav.app import presets
from mjxnav.app.tools import check_env as _check_env
from mjxnav.baselines import named_policies
from mjxnav.errors import ConfigError
from mjxnav.renderer import pallas as renderer_pallas

SECTIONS = ('physics', 'env', 'render', 'meta', 'train', 'profile')
# What each section needs of the env (`app.tools.NEEDS`).
_NEEDS = {'physics': ('physics',), 'env': ('physics',), 'render': ('physics', 'a camera'),
          'train': ('discrete actions',), 'profile': ('discrete actions',)}


def check_env(name: str, sections: Sequence[str], env_kwargs: dict | None = None) -> None:
  """Raises a one-line ConfigError unless env `name` can serve every section."""
  needs = sorted({n for sec in sections for n in _NEEDS.get(sec, ())})
  _check_env(name, env_kwargs, needs)


def learner_configs(learners: Sequence[str], overrides: Sequence[str] = (),
                    variants: Sequence[Sequence[str]] = ()) -> dict[str, dqn.DQNConfig]:
  """The train and profile sections' config of each learner: the GPU reproduction's
  low-level settings (`presets.LOW_LEVEL`) with `key=value` overrides (the CLI's --set).

  `variants`: each `(name, 'key=value', ...)` adds a row `<first learner>+<name>`, the
  first learner's settings with these overrides too (the CLI's --variant): several
  settings timed in one process, against one env step.
  """
  configs = {name: config_lib.apply_overrides(presets.LOW_LEVEL[name], list(overrides))
             for name in learners}
  for name, *changes in variants:
    if not changes:
      raise ConfigError(f'variant {name!r} changes nothing: give it KEY=VALUE settings')
    base = learners[0]
    configs[f'{base}+{name}'] = config_lib.apply_overrides(configs[base], changes)
  return configs


@dataclasses.dataclass
class Row:
  section: str
  env: str
  num_envs: int
  value: float  # per second
  unit: str
  compile_s: float
  ratio: float | None = None  # against the section's baseline (noted in `note`)
  note: str = ''
  # The device allocator's peak since the process began (JAX cannot reset it): an upper
  # bound for this row, which includes every row before it.
  peak_mem_mb: float | None = None


def device_description() -> str:
  d = jax.devices()[0]
  kind = getattr(d, 'device_kind', d.platform)
  return f'{d.platform}:{kind} x{jax.device_count()} ({platform.node()})'


def peak_memory_mb() -> float | None:
  try:
    stats = jax.devices()[0].memory_stats()
  except Exception:  # noqa: BLE001
    return None
  if not stats or 'peak_bytes_in_use' not in stats:
    return None
  return stats['peak_bytes_in_use'] / 2**20


def time_fn(fn: Callable, args: tuple, repeats: int = 5) -> tuple[float, float, Any]:
  """(compile seconds, median seconds per call, last output) of a jitted `fn`."""
  t0 = time.perf_counter()
  out = jax.block_until_ready(fn(*args))
  compile_s = time.perf_counter() - t0
  out = jax.block_until_ready(fn(*args))  # warm-up
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - t0)
  return compile_s, statistics.median(times), out


def _batched_reset(env, num_envs: int, seed: int = 0):
  keys = jax.random.split(jax.random.PRNGKey(seed), num_envs)
  return jax.block_until_ready(jax.jit(jax.vmap(env.reset))(keys))


def bench_physics_and_env(env, name: str, num_envs: int, scan_steps: int = 10,
                          repeats: int = 5, action: int = 0) -> list[Row]:
  """Physics-only (mjx.step x substeps) vs the env step with observations."""
  states = _batched_reset(env, num_envs)
  ctrl = jnp.asarray(states.pipeline_state.ctrl[0]) * 0
  if env.num_actions is not None:  # the controls of `action` (the Turtlebot's wheels)
    ctrl = jax.jit(env.step)(jax.tree.map(lambda x: x[0], states),
                             jnp.int32(action)).pipeline_state.ctrl

  @jax.jit
  def physics(data):
    def body(d, _):
      d = jax.vmap(lambda x: env.simulate(x, ctrl))(d)
      return d, None
    return jax.lax.scan(body, data, None, length=scan_steps)[0]

  if env.num_actions is not None:
    acts = jnp.zeros((num_envs,), jnp.int32) + action
  else:
    acts = jnp.zeros((num_envs, env.action_size), jnp.float32)

  @jax.jit
  def env_step(s):
    def body(s, _):
      return jax.vmap(env.step)(s, acts), None
    return jax.lax.scan(body, s, None, length=scan_steps)[0]

  c_phys, t_phys, _ = time_fn(physics, (states.pipeline_state,), repeats)
  c_env, t_env, _ = time_fn(env_step, (states,), repeats)
  phys_rate = num_envs * scan_steps / t_phys
  env_rate = num_envs * scan_steps / t_env
  mem = peak_memory_mb()
  return [
      Row('physics', name, num_envs, phys_rate, 'env-steps/s', c_phys,
          note=f'{env.n_substeps} mjx.step per env step', peak_mem_mb=mem),
      Row('env', name, num_envs, env_rate, 'env-steps/s', c_env, env_rate / phys_rate,
          note='ratio: env step with obs / physics only', peak_mem_mb=mem)]


def bench_render(env, name: str, num_envs: int, repeats: int = 5,
                 with_mjx_ray: bool = True) -> list[Row]:
  """The renderer alone vs vmapped per-pixel `mjx.ray` along the same rays."""
  renderer = env.renderer
  states = _batched_reset(env, num_envs)
  data = states.pipeline_state
  render = jax.jit(jax.vmap(lambda d: renderer.render(d)[0]))
  c_r, t_r, _ = time_fn(render, (data,), repeats)
  rate = num_envs / t_r
  # Depth alone: what per-pixel mjx.ray computes, so the like-for-like comparison.
  c_d, t_d, _ = time_fn(jax.jit(jax.vmap(renderer.depth)), (data,), repeats)
  depth_rate = num_envs / t_d
  size = f'{renderer.width}x{renderer.height}'
  ray_rate = None
  if with_mjx_ray:
    model = env.mjx_model
    exclude = int(getattr(env, '_base_body', -1))  # the Turtlebot's own body (-1: none)

    def one(d):
      origin, dirs = renderer.rays(d)
      flat = dirs.reshape(-1, 3)
      dist, _ = jax.vmap(lambda v: mjx.ray(model, d, origin, v, bodyexclude=exclude))(flat)
      return dist.reshape(dirs.shape[:2])

    ray = jax.jit(jax.vmap(one))
    c_m, t_m, _ = time_fn(ray, (data,), max(2, repeats // 2))
    ray_rate = num_envs / t_m
  per_ray = (lambda r: r / ray_rate) if ray_rate else (lambda r: None)
  rows = [Row('render', name, num_envs, rate, 'frames/s', c_r, per_ray(rate),
              note=f'{size} rgb, {renderer.shading} shading' +
              ('; ratio: / per-pixel mjx.ray' if ray_rate else ''),
              peak_mem_mb=peak_memory_mb()),
          Row('depth', name, num_envs, depth_rate, 'frames/s', c_d, per_ray(depth_rate),
              note=f'{size} depth only' + ('; ratio: / per-pixel mjx.ray' if ray_rate else ''))]
  if jax.default_backend() == 'gpu' and renderer_pallas.unsupported(renderer) is None:
    # The other shading of the same frames, in the same run (on a CPU the fused kernel
    # only runs interpreted: not worth timing).
    other = renderer.with_shading('xla' if renderer.shading == 'pallas' else 'pallas')
    c_o, t_o, _ = time_fn(jax.jit(jax.vmap(lambda d: other.render(d)[0])), (data,), repeats)
    rows.append(Row('render', name, num_envs, num_envs / t_o, 'frames/s', c_o,
                    per_ray(num_envs / t_o), note=f'{size} rgb, {other.shading} shading' +
                    ('; ratio: / per-pixel mjx.ray' if ray_rate else '')))
  if ray_rate:
    rows.append(Row('mjx.ray', name, num_envs, ray_rate, 'frames/s', c_m,
                    note='per-pixel mjx.ray along the same rays (depth only)'))
  return rows


def print_table(rows: Sequence[Row], file=None):
  head = f'{"section":<9} {"env":<22} {"envs":>6} {"rate":>14} {"unit":<12} {"ratio":>7} {"compile":>8}  note'
  print(head, file=file)
  for r in rows:
    ratio = f'{r.ratio:.2f}' if r.ratio is not None else ''
    # Rates in whole units; a profile's microseconds per env step to three figures.
    value = f'{r.value:,.0f}' if abs(r.value) >= 100 else f'{r.value:.3g}'
    print(f'{r.section:<9} {r.env:<22} {r.num_envs:>6} {value:>14} {r.unit:<12} '
          f'{ratio:>7} {r.compile_s:>7.1f}s  {r.note}', file=file)


def write_json(rows: Sequence[Row], path: str, extra: dict | None = None):
  out = {'device': device_description(), 'jax': jax.__version__,
         'date': time.strftime('%Y-%m-%d %H:%M:%S'),
         'rows': [dataclasses.asdict(r) for r in rows], **(extra or {})}
  with open(path, 'w') as f:
    json.dump(out, f, indent=1)


def time_training_chunks(trainer, ts, chunks: int):
  """Runs `trainer.run_chunk` once (compile + first chunk), then `chunks` more, each
  timed to completion. Returns (train state, last chunk's metrics, first-call seconds,
  list of the timed chunks' seconds)."""
  t0 = time.perf_counter()
  ts, m = trainer.run_chunk(ts)
  jax.block_until_ready(ts.iteration)
  compile_s = time.perf_counter() - t0
  times = []
  for _ in range(chunks):
    t0 = time.perf_counter()
    ts, m = trainer.run_chunk(ts)
    jax.block_until_ready(ts.iteration)
    times.append(time.perf_counter() - t0)
  return ts, m, compile_s, times


def _bench_config(cfg: dqn.DQNConfig, num_envs: int) -> dqn.DQNConfig:
  """`cfg` at `num_envs` envs, with a replay sized for a benchmark (DQN)."""
  return dataclasses.replace(cfg, num_envs=num_envs, burn_in=num_envs * 4,
                             replay_size=max(num_envs * 64, 65_536),
                             iterations_per_chunk=max(1, 50 // cfg.rollout_steps)
                             if cfg.algorithm == 'pqn' else 50)


def bench_train(env, env_name: str, num_envs: int, configs: dict[str, dqn.DQNConfig],
                chunks: int = 3, env_rate: float | None = None) -> list[Row]:
  """End-to-end training throughput of each learner (act + learn; DQN after burn-in),
  with the ratio to `env_rate` (the env step of the same run) where given."""
  rows = []
  for name, base in configs.items():
    cfg = _bench_config(base, num_envs)
    trainer = dqn.make_train(env, cfg)
    ts = trainer.init(jax.random.PRNGKey(0))
    _, _, compile_s, times = time_training_chunks(trainer, ts, chunks)
    dt = statistics.median(times)
    steps = cfg.steps_per_chunk / dt
    ups = cfg.iterations_per_chunk * _updates_per_iteration(cfg) / dt
    rows.append(Row('train', env_name, num_envs, steps, 'env-steps/s', compile_s,
                    steps / env_rate if env_rate else None,
                    note=f'{name}: {_describe(cfg)}; {ups:,.0f} updates/s' +
                    ('; ratio: / env step' if env_rate else ''), peak_mem_mb=peak_memory_mb()))
  return rows


def _updates_per_iteration(cfg: dqn.DQNConfig) -> int:
  return cfg.epochs * cfg.minibatches if cfg.algorithm == 'pqn' else cfg.updates_per_iteration


def _describe(cfg: dqn.DQNConfig) -> str:
  if cfg.algorithm == 'pqn':
    return (f'T={cfg.rollout_steps} epochs={cfg.epochs} minibatches={cfg.minibatches} '
            f'({cfg.rollout_samples // cfg.minibatches:,} samples each)')
  return f'K={cfg.updates_per_iteration} B={cfg.batch_size} replay ratio {cfg.replay_ratio:.2g}'


def bench_profile(env, env_name: str, num_envs: int, configs: dict[str, dqn.DQNConfig],
                  repeats: int = 5) -> list[Row]:
  """Where each learner's iteration goes (`dqn.Trainer.parts`): acting against
  learning, in microseconds per env step, each a share of the whole iteration."""
  rows = []
  for name, base in configs.items():
    cfg = _bench_config(base, num_envs)
    trainer = dqn.make_train(env, cfg)
    ts = trainer.init(jax.random.PRNGKey(0))
    ts, _, _, _ = time_training_chunks(trainer, ts, 1)  # DQN: past the burn-in
    act, learn = trainer.parts['act'], trainer.parts['learn']
    c_a, t_act, (ts2, data) = time_fn(act, (ts,), repeats)
    c_l, t_learn, _ = time_fn(learn, (ts2, data), repeats)
    _, _, _, times = time_training_chunks(trainer, ts, 2)
    t_iter = statistics.median(times) / cfg.iterations_per_chunk
    t_act, t_learn = t_act / cfg.iterations_per_chunk, t_learn / cfg.iterations_per_chunk
    per = 1e6 / cfg.steps_per_iteration  # microseconds per env step
    for part, t, c, what in (
        ('act', t_act, c_a, 'Q-net on every env + env step + ' +
         ('replay add' if cfg.algorithm == 'dqn' else 'Q(lambda) targets')),
        ('learn', t_learn, c_l, ('replay sampling + K updates (online and target nets)'
                                 if cfg.algorithm == 'dqn' else 'epochs x minibatch steps')),
        ('iteration', t_iter, 0.0, 'the whole iteration, inside a chunk')):
      rows.append(Row('profile', env_name, num_envs, t * per, 'us/env-step', c,
                      t / t_iter, note=f'{name} {part}: {what}; ratio: share of the iteration'))
  return rows


def bench_meta(env, env_name: str, num_envs: int, n_steps: int = 10,
               low: Sequence[Any] | None = None, repeats: int = 3) -> list[Row]:
  """The meta-step: N low-level steps with policy inference, in env-steps/s.

  `low`: low-level policies (default: the robot's named behaviours, e.g. the hexapod's
  gaits; else two fresh Q-networks of the paper's size, so inference costs what trained
  ones cost).
  """
  if low is None:
    low = list(named_policies(env).values())
  if not low:
    spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    net = dqn.make_network(dqn.DQNConfig(), env.num_actions, len(spec.shape))
    low = [dqn.GreedyPolicy(f'pi{i + 1}', net,
                            net.init(jax.random.PRNGKey(i), jnp.zeros((1,) + spec.shape, spec.dtype)))
           for i in range(2)]
  meta = hier.MetaEnv(env, low, n_steps)
  states = _batched_reset(meta, num_envs)
  acts = jnp.arange(num_envs, dtype=jnp.int32) % meta.num_actions
  step = jax.jit(jax.vmap(meta.step))
  c, t, _ = time_fn(step, (states, acts), repeats)
  return [Row('meta', env_name, num_envs, num_envs * n_steps / t, 'env-steps/s', c,
              note=f'N={n_steps}, {len(low)} policies evaluated per step',
              peak_mem_mb=peak_memory_mb())]


def run(env_names: Sequence[str], num_envs: Sequence[int], sections: Sequence[str],
        json_path: str | None = None, train_configs: dict[str, dqn.DQNConfig] | None = None,
        n_steps: int = 10, env_kwargs: dict | None = None) -> list[Row]:
  """All asked-for sections for every env and batch size (envs built with the config
  overrides `env_kwargs`); prints as it goes. `train_configs`: the learners of the train
  and profile sections (default `learner_configs(('dqn', 'pqn'))`)."""
  if json_path:
    config_lib.check_out_file(json_path, ('json',))
  configs = train_configs or learner_configs(('dqn', 'pqn'))
  rows: list[Row] = []
  print(f'device: {device_description()}, jax {jax.__version__}')

  def report(new: list[Row]) -> None:
    if not new:
      return
    print_table(new)
    print(flush=True)
    rows.extend(new)
    if json_path:
      write_json(rows, json_path)

  for name in env_names:
    env = envs.make(name, **(env_kwargs or {}))
    for n in num_envs:
      new: list[Row] = []
      env_rate = None
      if 'physics' in sections or 'env' in sections:
        new += bench_physics_and_env(env, name, n)
        env_rate = new[-1].value
      if 'render' in sections and getattr(env, 'renderer', None) is not None:
        # Per-pixel mjx.ray holds envs x pixels x geoms distances (3.3 GB at 8,192
        # envs on the compound course): beyond that it is skipped.
        new += bench_render(env, name, n, with_mjx_ray=n <= 8192)
      if 'meta' in sections:
        new += bench_meta(env, name, n, n_steps)
      report(new)
      # A learner at a time: each is a long compile and run, and a run stopped early
      # keeps (and has printed) the learners before it.
      for learner, cfg in configs.items():
        if 'train' in sections:
          report(bench_train(env, name, n, {learner: cfg}, env_rate=env_rate))
        if 'profile' in sections:
          report(bench_profile(env, name, n, {learner: cfg}))
  return rows
