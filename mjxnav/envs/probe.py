"""Probe envs: tiny brax-style discrete envs whose optimal Q-values are known.

Each isolates one part of a value learner (after A. Jones, "Debugging RL, without the
agonizing pain", and bsuite): if a probe fails, the bug is in the part it isolates.
All are unbatched, jit-able, follow `mjxnav.envs.base`'s info keys, and take an int32
scalar action. Optimal values below are for discount `gamma` (the learner's).

| name | obs | actions | episode | Q* |
| --- | --- | --- | --- | --- |
| `probe-constant` | f32 (1,) = 0 | 1 | 1 step, r=+1 | Q=1 (value/terminal handling) |
| `probe-obs-reward` | f32 (1,) = +-1 | 1 | 1 step, r=obs | Q(o)=o (the network sees obs) |
| `probe-discount` | f32 (1,) = 0, then 1 | 1 | 2 steps, r=0 then +1 | Q(0)=gamma, Q(1)=1 (bootstrap) |
| `probe-action-reward` | f32 (1,) = 0 | 2 | 1 step, r=+1 for a=1, -1 for a=0 | Q=(-1, +1) (action selection) |
| `probe-obs-action` | f32 (1,) = +-1 | 2 | 1 step, r=+1 if a matches obs | Q(o,a)=+-1 |
| `probe-continuing` | f32 (1,) = 0 | 1 | never terminates, r=+1 (time limit only) | Q=1/(1-gamma) iff truncation bootstraps |
| `probe-fault` | f32 (1,) = 0 | 1 | like constant; ~half the envs fault (NaN obs, reward 1e6, `fault`=1) | Q=1 iff faults never reach the loss |
| `probe-pixel-corridor` | u8 (12, 16, 3) | 3 | dodge obstacles down a 3-lane corridor | see `PixelCorridor` |
| `probe-spring` | f32 (2,) = (x, v) | 2 | a 1-DoF MJX spring, r=+1 per step, time limit only | physics faults: see `Spring` |

`probe-discount` puts `info['duration']` = (d0, d1) (default (1, 1)) like a meta-env, so
with the SMDP discount Q(0) = gamma**d0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjxnav import config as config_lib
from mjxnav.envs import base  # (imports mjx quietly, before brax)
from mjxnav.envs.base import stack_info
from mjxnav._mjx import mujoco
from mjxnav.errors import unknown
from brax.envs import base as brax_base  # noqa: E402

State = brax_base.State


def _info(rng, success=0.0, collision=0.0, fault=0.0, progress=0.0, **extra):
  info = stack_info(xy=jnp.zeros(2), progress=progress, region=0, success=success,
                    collision=collision, fault=fault, rng=rng)
  info.update(extra)
  return info


class ProbeEnv(base.NavEnv):
  """Base of the probes: a scalar-observation episode of `horizon` steps.

  Subclasses define `_obs(phase, ctx)` and `_reward(phase, ctx, action)`; `phase` counts
  steps within the episode (int32), `ctx` is a per-episode random context (float32).
  """

  num_actions = 1
  horizon = 1

  def _context(self, rng):
    return jnp.zeros((), jnp.float32)

  def _obs(self, phase, ctx):
    return jnp.zeros((1,), jnp.float32)

  def _reward(self, phase, ctx, action):
    raise NotImplementedError

  def _extra_info(self, phase):
    return {}

  def reset(self, rng: jax.Array) -> State:
    rng, sub = jax.random.split(rng)
    ctx = self._context(sub)
    phase = jnp.zeros((), jnp.int32)
    info = _info(rng, phase=phase, ctx=ctx, **self._extra_info(phase))
    return State(pipeline_state=None, obs=self._obs(phase, ctx),
                 reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), jnp.float32),
                 metrics={}, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    phase, ctx = state.info['phase'], state.info['ctx']
    reward = self._reward(phase, ctx, action).astype(jnp.float32)
    nphase = phase + 1
    done = (nphase >= self.horizon).astype(jnp.float32)
    info = dict(state.info)
    info.update(phase=nphase, success=done, **self._extra_info(phase))
    return state.replace(obs=self._obs(nphase, ctx), reward=reward, done=done, info=info)

  @property
  def observation_size(self):
    return 1

  @property
  def action_size(self) -> int:
    return 1

  @property
  def backend(self) -> str:
    return 'probe'


class Constant(ProbeEnv):
  """One step, one action, reward +1: Q* = 1."""

  def _reward(self, phase, ctx, action):
    return jnp.ones(())


class ObsReward(ProbeEnv):
  """One step, obs = +-1 at random, reward = obs: Q*(o) = o."""

  def _context(self, rng):
    return jnp.where(jax.random.bernoulli(rng), 1.0, -1.0).astype(jnp.float32)

  def _obs(self, phase, ctx):
    return jnp.reshape(ctx, (1,))

  def _reward(self, phase, ctx, action):
    return ctx


class Continuing(ProbeEnv):
  """Reward +1 every step, never terminal: episodes end by the time limit only.

  A learner that bootstraps through truncation learns Q* = 1 / (1 - gamma); one that
  treats the time limit as terminal learns less (the steps left are not observed).
  """

  horizon = 2**30

  def _reward(self, phase, ctx, action):
    return jnp.ones(())

  def step(self, state, action):
    out = super().step(state, action)
    out.info['success'] = jnp.zeros(())
    return out


@dataclasses.dataclass(frozen=True)
class DiscountConfig(config_lib.Validated):
  """`probe-discount`'s option: `info['duration']` of its two steps (one per step: an
  index past the end would clamp silently under jit)."""
  duration: tuple[int, ...] = config_lib.field((1, 1), ge=1, min_len=2, max_len=2)


class Discount(ProbeEnv):
  """Two steps: obs 0 (reward 0) then obs 1 (reward +1, done).

  Q*(0) = gamma (per-step discount) or gamma**d0 (SMDP discount, d0 = duration[0]);
  Q*(1) = 1. Puts `info['duration']` (int32) like a meta-env.
  """

  horizon = 2

  def __init__(self, config: DiscountConfig | None = None):
    self.duration = (config or DiscountConfig()).duration

  def _obs(self, phase, ctx):
    return jnp.reshape(jnp.minimum(phase, 1).astype(jnp.float32), (1,))

  def _reward(self, phase, ctx, action):
    return (phase == 1).astype(jnp.float32)

  def _extra_info(self, phase):
    d = jnp.asarray(self.duration, jnp.int32)
    return {'duration': d[jnp.clip(phase, 0, 1)]}


class ActionReward(ProbeEnv):
  """One step, two actions: reward +1 for action 1, -1 for action 0."""

  num_actions = 2

  def _reward(self, phase, ctx, action):
    return jnp.where(action == 1, 1.0, -1.0)


class ObsAction(ProbeEnv):
  """One step, obs = +-1, two actions: reward +1 if (a == 1) == (obs > 0), else -1."""

  num_actions = 2

  def _context(self, rng):
    return jnp.where(jax.random.bernoulli(rng), 1.0, -1.0).astype(jnp.float32)

  def _obs(self, phase, ctx):
    return jnp.reshape(ctx, (1,))

  def _reward(self, phase, ctx, action):
    return jnp.where((action == 1) == (ctx > 0), 1.0, -1.0)


class Fault(Constant):
  """Like `Constant`, but about half of the episodes end in a physics fault.

  A fault step returns a NaN observation, reward 1e6 and `fault` = 1 (done), as an
  unsanitised blow-up would. A learner that keeps faults out of its loss learns Q = 1.
  Whether an episode faults is drawn at reset (`info['ctx']`); under next-step
  auto-reset each env replays its first episode, so about half of the envs always
  fault and the others never do.
  """

  def _context(self, rng):
    return jax.random.bernoulli(rng).astype(jnp.float32)

  def step(self, state, action):
    out = super().step(state, action)
    bad = state.info['ctx'] > 0
    out.info['fault'] = bad.astype(jnp.float32)
    out.info['success'] = jnp.where(bad, 0.0, out.info['success'])
    return out.replace(obs=jnp.where(bad, jnp.nan, out.obs),
                       reward=jnp.where(bad, 1e6, out.reward))


@dataclasses.dataclass(frozen=True)
class PixelCorridorConfig(config_lib.Validated):
  """`probe-pixel-corridor`'s option: rows with an obstacle to pass."""
  length: int = config_lib.field(10, ge=1)


class PixelCorridor(base.NavEnv):
  """A 3-lane corridor seen from above in a 12x16 RGB uint8 image; dodge the obstacles.

  The robot sits in lane 0..2 of row `row`; every row 1..`length` has one obstacle in
  a random lane. Actions: 0 = left, 1 = straight, 2 = right (a lane change, clipped at
  the walls), each also advancing one row. Entering the obstacle's lane is a collision
  (reward -1, done); a safe step earns +1; passing the last row is success (done). A
  safe move always exists, so the optimum is `length` reward in `length` steps (success
  1.0), while a uniformly random policy survives a step with probability ~2/3
  (success ~ (2/3)**length).

  Image (H=12 rows of pixels, W=16): three 4-pixel bands, bottom = the robot's row,
  above it the next two rows; lanes are 4 px wide between 2-px grey walls. Robot green,
  obstacles red, floor black, past-the-goal rows blue. Only pixels say where the
  obstacles are, so acting well requires seeing.
  """

  num_actions = 3
  H, W = 12, 16

  def __init__(self, config: PixelCorridorConfig | None = None):
    self.length = (config or PixelCorridorConfig()).length

  def reset(self, rng: jax.Array) -> State:
    rng, sub = jax.random.split(rng)
    obstacles = jax.random.randint(sub, (self.length + 3,), 0, 3).astype(jnp.int32)
    # Row 0 is the start row (no obstacle); rows past the end are the goal area.
    idx = jnp.arange(self.length + 3)
    obstacles = jnp.where((idx == 0) | (idx > self.length), -1, obstacles)
    lane = jnp.ones((), jnp.int32)
    row = jnp.zeros((), jnp.int32)
    info = _info(rng, obstacles=obstacles, lane=lane, row=row)
    return State(pipeline_state=None, obs=self._render(obstacles, lane, row),
                 reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), jnp.float32),
                 metrics={}, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    info = dict(state.info)
    obstacles = info['obstacles']
    lane = jnp.clip(info['lane'] + action.astype(jnp.int32) - 1, 0, 2)
    row = info['row'] + 1
    collision = obstacles[row] == lane
    success = (row >= self.length) & ~collision
    done = collision | success
    reward = jnp.where(collision, -1.0, 1.0).astype(jnp.float32)
    info.update(lane=lane, row=row, collision=collision.astype(jnp.float32),
                success=success.astype(jnp.float32),
                progress=(row / self.length).astype(jnp.float32))
    return state.replace(obs=self._render(obstacles, lane, row), reward=reward,
                         done=done.astype(jnp.float32), info=info)

  def _render(self, obstacles, lane, row):
    # Bands top to bottom: row+2, row+1, row (3 bands of 4 pixel rows).
    rows = row + jnp.array([2, 1, 0])
    obs_lane = obstacles[jnp.clip(rows, 0, self.length + 2)]
    past = rows > self.length
    lanes = jnp.arange(3)
    red = (obs_lane[:, None] == lanes[None, :]).astype(jnp.uint8) * 255
    green = ((jnp.arange(3)[:, None] == 2) & (lanes[None, :] == lane)).astype(jnp.uint8) * 255
    blue = jnp.broadcast_to(past[:, None], (3, 3)).astype(jnp.uint8) * 160
    cells = jnp.stack([red, green, blue], -1)                  # (3 bands, 3 lanes, 3)
    img = jnp.repeat(jnp.repeat(cells, 4, axis=0), 4, axis=1)  # (12, 12, 3)
    wall = jnp.full((self.H, 2, 3), 128, jnp.uint8)
    return jnp.concatenate([wall, img, wall], axis=1)          # (12, 16, 3)

  @property
  def observation_size(self):
    return (self.H, self.W, 3)

  @property
  def action_size(self) -> int:
    return 1

  @property
  def backend(self) -> str:
    return 'probe'


SPRING_XML = """<mujoco model="probe-spring">
  <option timestep="{timestep}" integrator="Euler"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" stiffness="{stiffness}"/>
      <geom type="sphere" size="0.05" mass="1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor name="push" joint="x" gear="1"/></actuator>
</mujoco>"""


@dataclasses.dataclass(frozen=True)
class SpringConfig(config_lib.Validated):
  """`probe-spring`'s options (see `Spring`)."""
  stiffness: float = config_lib.field(10.0, ge=0.0)  # N/m
  timestep: float = config_lib.field(0.01, gt=0.0)   # s, of a physics step
  n_substeps: int = config_lib.field(25, ge=1)       # physics steps per control step
  push: float = 1.0  # N, of action 1: any finite force, either way
  nan_at_step: int = config_lib.field(-1, ge=-1)     # -1: never


class Spring(base.MjxEnv):
  """The smallest MJX env: a 1 kg mass on a slide joint with a spring, for physics faults.

  obs = (x, v) float32 (2,); action 0 holds (no force), action 1 pushes with `push`
  newtons for the control period (`n_substeps` physics steps). Reward +1 per step; the
  episode ends only by the time limit, or by a physics fault (`done`, `fault` = 1,
  obs and reward zeroed by `base.sanitize`).

  Symplectic Euler integrates a spring stably only while timestep * sqrt(stiffness)
  < 2. The defaults are stable; `stiffness=1e6` (10x past the limit at 0.01 s) makes
  every push blow up: the amplitude grows ~100x per physics step, so within one
  control step of 25 substeps qvel overflows to inf and then NaN. From rest with no
  push the state stays exactly zero, so an episode faults exactly on its first push.
  `nan_at_step=k` instead writes NaN into qvel before the physics of episode step k
  (0-based): every episode then faults on its step k.
  """

  num_actions = 2

  def __init__(self, config: SpringConfig | None = None):
    c = config or SpringConfig()
    mj_model = mujoco.MjModel.from_xml_string(
        SPRING_XML.format(timestep=c.timestep, stiffness=c.stiffness))
    super().__init__(mj_model, c.n_substeps)
    self.push = float(c.push)
    self.nan_at_step = c.nan_at_step

  def _obs(self, data):
    return jnp.concatenate([data.qpos, data.qvel]).astype(jnp.float32)

  def reset(self, rng: jax.Array) -> State:
    data = self.make_data(jnp.zeros(1))
    zero = jnp.zeros((), jnp.float32)
    info = _info(rng, t=jnp.zeros((), jnp.int32))
    return State(pipeline_state=data, obs=self._obs(data), reward=zero, done=zero,
                 metrics={}, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    data = state.pipeline_state
    t = state.info['t']
    if self.nan_at_step >= 0:
      data = data.replace(qvel=jnp.where(t == self.nan_at_step, jnp.nan, data.qvel))
    ctrl = jnp.where(action == 1, self.push, 0.0).reshape(1)
    data = self.simulate(data, ctrl)
    fault = base.physics_fault(data)
    f = fault.astype(jnp.float32)
    info = dict(state.info)
    info.update(t=t + 1, fault=f, xy=base.sanitize(data.qpos[0] * jnp.array([1.0, 0.0]),
                                                   fault))
    return state.replace(pipeline_state=data, obs=base.sanitize(self._obs(data), fault),
                         reward=jnp.where(fault, 0.0, 1.0).astype(jnp.float32), done=f,
                         info=info)

  @property
  def observation_size(self):
    return 2

  @property
  def action_size(self) -> int:
    return 1


def make_probe(kind: str, **kwargs) -> brax_base.Env:
  """Builds the probe env `kind` (see the module table)."""
  classes = {'constant': Constant, 'obs-reward': ObsReward, 'discount': Discount,
             'continuing': Continuing,
             'action-reward': ActionReward, 'obs-action': ObsAction, 'fault': Fault,
             'pixel-corridor': PixelCorridor, 'spring': Spring}
  if kind not in classes:
    raise unknown('probe', kind, classes)
  config = CONFIGS.get(kind)
  if config is None:
    return classes[kind](**kwargs)  # no options: an unknown one is a TypeError
  return classes[kind](config_lib.build(config, kwargs, f'probe-{kind}'))


# The probes with options, and their config classes.
CONFIGS = {'discount': DiscountConfig, 'pixel-corridor': PixelCorridorConfig,
           'spring': SpringConfig}
