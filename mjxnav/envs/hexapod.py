"""The hexapod env: a six-legged robot walking a straight course along +x.

Courses (`HexapodConfig.course`):
  terrain  flat start, a tall step-up/step-down block across the course (too tall for
           the fast gait's low steps, low enough for the high gait), flat again, goal.
  flat     flat ground to a goal further out (gait speeds, brax PPO smoke test).

The robot (`mjxnav/models/hexapod.xml`) is driven by 18 position servos; the action is
their joint targets in rad, float32 (18,), leg-major (leg 1 coxa, femur, tibia, ...),
clipped to the servo ranges. The CPG gaits of `mjxnav.cpg` produce such actions.

Reward per control step: `forward_reward` x (torso x gain in metres), minus
`fall_penalty` on a fall. The episode ends (`done`) on a fall (torso too low over the
local ground or tilted past `max_tilt_deg`; `info['collision'] = 1`), on reaching the
goal line (`info['success'] = 1`), and on a physics fault (`info['fault'] = 1`; the
state is rolled back to the last finite one and obs/reward are zeroed). Time limits
come from brax's `EpisodeWrapper`; `env.episode_length` is a sensible default.

Observations (`HexapodConfig.obs`):
  rgb      uint8 (48, 64, 3), the torso camera `head` (mjxnav.renderer.Renderer).
  proprio  float32 (46,): joint angles (18), joint velocities (18), gravity direction in
           the torso frame (3), torso linear velocity in the torso frame (3), torso
           angular velocity (3), torso height above the local ground (1).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import config as config_lib
from mjxnav import cpg
from mjxnav._mjx import mujoco
from mjxnav.envs.base import MjxEnv, State, physics_fault, sanitize, stack_info
from mjxnav.errors import ConfigError, ModelError
from mjxnav.renderer import Renderer

MODEL_PATH = os.path.join(os.path.dirname(os.path.dirname(__file__)), 'models',
                          'hexapod.xml')

# Course geometry collides with the feet and the torso capsule (conaffinity 1).
OBSTACLE_CONTYPE = 1


@dataclasses.dataclass(frozen=True)
class HexapodCourse:
  """A straight course along +x, usable inside jit.

  Regions (`region_names`): 0 'flat', 1 'obstacle' (the block plus a margin before
  and after it, measured at the torso: there the high gait is needed); -1 off the
  course. Progress is the torso's x from `start_x` (0) to `goal_x` (1), clipped.

  Attributes:
    name: course name.
    goal_x: x of the goal line, m (the goal region is x >= goal_x).
    obstacle: (x_start, length, height) of the block in m, or None.
    zone_before: the obstacle region starts this far (m) before the block's face.
    zone_after: and ends this far (m) after the block's back edge.
    start_x: the robot's start x, m.
    half_width: |y| beyond this is off the course, m.
  """

  name: str
  goal_x: float
  obstacle: tuple[float, float, float] | None = None
  zone_before: float = 0.35
  zone_after: float = 0.25
  start_x: float = 0.0
  half_width: float = 0.5

  region_names = ('flat', 'obstacle')

  @property
  def zone(self) -> tuple[float, float]:
    """The obstacle region's x interval (empty if there is no obstacle)."""
    if self.obstacle is None:
      return (math.inf, math.inf)
    x0, length, _ = self.obstacle
    return (x0 - self.zone_before, x0 + length + self.zone_after)

  def region_at(self, xy: jax.Array) -> jax.Array:
    """Region label at `xy` (float (..., 2)), int32 (...)."""
    x, y = xy[..., 0], xy[..., 1]
    lo, hi = self.zone
    label = jnp.where((x >= lo) & (x < hi), 1, 0)
    inside = ((jnp.abs(y) <= self.half_width) & (x >= self.start_x - 0.5) &
              (x <= self.goal_x + 0.5))
    return jnp.where(inside, label, -1).astype(jnp.int32)

  def progress(self, xy: jax.Array) -> jax.Array:
    """Progress at `xy` (float (..., 2)): 0 at the start, 1 at the goal; float32 (...)."""
    p = (xy[..., 0] - self.start_x) / (self.goal_x - self.start_x)
    return jnp.clip(p, 0.0, 1.0).astype(jnp.float32)

  def ground_height(self, xy: jax.Array) -> jax.Array:
    """Height of the ground surface at `xy` (float (..., 2)), float32 (...)."""
    if self.obstacle is None:
      return jnp.zeros(xy.shape[:-1], jnp.float32)
    x0, length, height = self.obstacle
    on = (xy[..., 0] >= x0) & (xy[..., 0] <= x0 + length) & (
        jnp.abs(xy[..., 1]) <= self.half_width)
    return jnp.where(on, height, 0.0).astype(jnp.float32)

  def draw(self, ax, show_regions: bool = True, show_centreline: bool = True):
    """Draws the course from above on a matplotlib axis (metres): the obstacle region
    shaded, the block, the start and the goal line (as `arena.Course.draw`)."""
    import matplotlib.patches as patches
    w = self.half_width
    if show_regions and self.obstacle is not None:
      lo, hi = self.zone
      ax.add_patch(patches.Rectangle((lo, -w), hi - lo, 2 * w, color='0.9', lw=0,
                                     label='obstacle region'))
    if self.obstacle is not None:
      x0, length, height = self.obstacle
      ax.add_patch(patches.Rectangle((x0, -w), length, 2 * w, color='0.55', lw=0,
                                     label=f'block ({100 * height:.0f} cm)'))
    if show_centreline:
      ax.plot([self.start_x, self.goal_x], [0, 0], ':', color='0.4', lw=1)
    ax.axvline(self.goal_x, color='gold', lw=2)
    ax.plot(self.start_x, 0.0, 'o', color='limegreen', ms=8, mec='k')
    ax.set_aspect('equal')
    ax.set_xlim(self.start_x - 0.3, self.goal_x + 0.3)
    ax.set_ylim(-w - 0.1, w + 0.1)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')

  def add_to_spec(self, spec: mujoco.MjSpec) -> None:
    """Adds the course's geometry (the block) to a model spec."""
    if self.obstacle is None:
      return
    x0, length, height = self.obstacle
    g = spec.worldbody.add_geom()
    g.name = 'obstacle'
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [length / 2, self.half_width, height / 2]
    g.pos = [x0 + length / 2, 0.0, height / 2]
    g.contype = OBSTACLE_CONTYPE
    g.conaffinity = 0
    g.condim = 3
    g.friction = [1.0, 0.005, 0.0001]
    g.rgba = [0.75, 0.2, 0.15, 1.0]


def make_course(name: str, obstacle_height: float = 0.06,
                obstacle_x: float = 0.8) -> HexapodCourse:
  """The named course: 'terrain' (a 0.3 m block from x = `obstacle_x`, default 0.8 m,
  goal 1.8 m) or 'flat' (3 m)."""
  if name == 'terrain':
    return HexapodCourse('terrain', goal_x=1.8, obstacle=(obstacle_x, 0.3, obstacle_height))
  if name == 'flat':
    return HexapodCourse('flat', goal_x=3.0)
  raise ConfigError(f"unknown hexapod course {name!r}; known: flat, terrain")


@dataclasses.dataclass(frozen=True)
class HexapodConfig(config_lib.Validated):
  """Options of the hexapod env (each field's range declared beside it, checked on
  construction).

  Attributes:
    course: 'terrain' or 'flat'.
    obs: 'rgb' (camera, uint8 (48, 64, 3)) or 'proprio' (float32 (46,)).
    obstacle_height: height of the terrain course's block, m. The fast gait's feet
      clear ~0.03 m and cannot climb it; the high gait clears ~0.13 m.
    obstacle_x: where the block's face is, m along +x (it is 0.3 m long; the goal
      stays at 1.8 m). Moving it tests a meta-policy on a placement it did not train
      on: one that reads the camera sees the block move, a timer would not.
    n_substeps: physics steps (5 ms each) per control step.
    forward_reward: reward per metre of forward (+x) torso motion.
    fall_penalty: subtracted on the step that falls.
    fall_height: a fall is the torso centre lower than this over the local ground, m
      (it stands at ~0.113 m).
    max_tilt_deg: a fall is also the torso tilted more than this from upright, deg.
    reset_noise: half-width of the uniform noise on the initial joint angles (rad) and yaw.
    episode_length: default time limit in control steps (0: the course's default,
      `DEFAULT_EPISODE_LENGTH`); applied by `EpisodeWrapper`.
    width, height: camera image size in pixels.
    solver_iterations, ls_iterations: MJX Newton solver iterations.
  """

  course: Literal['terrain', 'flat'] = 'terrain'
  obs: Literal['rgb', 'proprio'] = 'rgb'
  obstacle_height: float = config_lib.field(0.06, gt=0.0, le=0.2)
  # The obstacle region (from 0.35 m before the face) starts at x >= 0.2 m, clear of
  # the start, and the 0.3 m block ends >= 0.2 m before the goal at 1.8 m.
  obstacle_x: float = config_lib.field(0.8, ge=0.55, le=1.3)
  n_substeps: int = config_lib.field(4, ge=1, le=50)
  forward_reward: float = config_lib.field(100.0, gt=0.0)
  fall_penalty: float = config_lib.field(10.0, ge=0.0)
  fall_height: float = config_lib.field(0.05, gt=0.0, lt=0.11)  # the torso stands at ~0.113 m
  max_tilt_deg: float = config_lib.field(60.0, gt=0.0, lt=180.0)
  reset_noise: float = config_lib.field(0.02, ge=0.0, le=0.3)
  episode_length: int = config_lib.field(0, ge=0)  # 0: the course's default
  width: int = config_lib.field(64, ge=8)
  height: int = config_lib.field(48, ge=8)
  solver_iterations: int = config_lib.field(5, ge=1)
  ls_iterations: int = config_lib.field(8, ge=1)


# Time limits (control steps of 20 ms). Terrain: 10 s, where the fast/high/fast switcher
# reaches the goal in ~8.4 s and the high gait alone crosses the block (~8 s) but not the
# goal (11.4 s): with a reward per metre, the returns then rank switcher > high > fast
# (with a longer limit the high gait would tie the switcher). Flat: 10 s (3 m at the
# fast gait's 0.34 m/s takes ~9 s).
DEFAULT_EPISODE_LENGTH = {'terrain': 500, 'flat': 500}
PROPRIO_SIZE = 46


def build_model(course: HexapodCourse, cfg: HexapodConfig) -> mujoco.MjModel:
  """Compiles the hexapod on `course` with `cfg`'s solver settings."""
  try:
    spec = mujoco.MjSpec.from_file(MODEL_PATH)
  except ValueError as e:
    raise ModelError(f'cannot load MJCF {MODEL_PATH}: {e}') from None
  course.add_to_spec(spec)
  model = spec.compile()
  model.opt.iterations = cfg.solver_iterations
  model.opt.ls_iterations = cfg.ls_iterations
  return model


class HexapodEnv(MjxEnv):
  """The hexapod on a straight course (brax `Env`; see the module docstring)."""
  observes_lazily = True  # `observation(state)`: the CPG gaits ignore observations

  def __init__(self, config: HexapodConfig = HexapodConfig()):
    self.config = config
    self.course = make_course(config.course, config.obstacle_height, config.obstacle_x)
    super().__init__(build_model(self.course, config), config.n_substeps)
    m = self.mj_model
    self.torso_id = m.body('torso').id
    self.foot_site_ids = np.array([m.site(f'leg{i}_foot').id for i in range(1, 7)])
    self.foot_radius = float(m.geom('leg1_foot').size[0])
    self.ctrl_low = jnp.asarray(m.actuator_ctrlrange[:, 0], jnp.float32)
    self.ctrl_high = jnp.asarray(m.actuator_ctrlrange[:, 1], jnp.float32)
    self.episode_length = config.episode_length or DEFAULT_EPISODE_LENGTH[config.course]
    self.init_qpos = self._standing_qpos()
    self._renderer = None
    if config.obs == 'rgb':
      self._renderer = self._build_renderer()

  def _standing_qpos(self) -> np.ndarray:
    """qpos of the standing pose with the feet 2 mm above the ground."""
    m = self.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[0] = self.course.start_x
    d.qpos[2] = 0.0
    mujoco.mj_kinematics(m, d)
    lowest = d.site_xpos[self.foot_site_ids, 2].min() - self.foot_radius
    qpos = m.qpos0.copy()
    qpos[0] = self.course.start_x
    qpos[2] = -lowest + 0.002
    return qpos.astype(np.float32)

  def _build_renderer(self):
    # Dense: the camera is tilted down (and pitches with the torso on the block), which
    # the per-column method would render levelled. The robot does not see itself.
    return Renderer.build(self.mj_model, 'head', self.config.width, self.config.height,
                          method='dense', exclude_bodies=('torso',))

  @property
  def renderer(self):
    """The camera's `mjxnav.renderer.Renderer` (None with obs='proprio')."""
    return self._renderer

  @property
  def observation_size(self):
    if self.config.obs == 'rgb':
      return (self.config.height, self.config.width, 3)
    return PROPRIO_SIZE

  @property
  def action_size(self) -> int:
    return self.mj_model.nu

  def gait_policies(self):
    """The CPG gaits `(fast, high)` at this env's control period."""
    return cpg.gait_policies(self.dt)

  # -- brax interface -------------------------------------------------------------

  def reset(self, rng: jax.Array) -> State:
    """Standing at the start, joint angles and yaw jittered by `reset_noise`."""
    rng, k_joint, k_yaw = jax.random.split(rng, 3)
    noise = self.config.reset_noise
    qpos = jnp.asarray(self.init_qpos)
    joints = qpos[7:] + jax.random.uniform(k_joint, (self.mj_model.nu,), minval=-noise,
                                           maxval=noise)
    yaw = jax.random.uniform(k_yaw, (), minval=-noise, maxval=noise)
    quat = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
    return self.reset_to(rng, qpos.at[3:7].set(quat).at[7:].set(joints))

  def reset_to(self, rng: jax.Array, qpos: jax.Array, qvel: jax.Array | None = None) -> State:
    """A fresh episode from a given physics state.

    Args:
      rng: PRNG key, kept as `info['rng']`.
      qpos: float (25,), free joint (x, y, z, quaternion w-x-y-z) then 18 joints.
      qvel: float (24,) or None (at rest).
    """
    data = self.make_data(qpos, qvel)
    data = data.replace(ctrl=jnp.zeros_like(data.ctrl))
    xy = data.qpos[:2]
    zero = jnp.zeros((), jnp.float32)
    info = stack_info(xy=xy, progress=self.course.progress(xy),
                      region=self.course.region_at(xy), success=zero, collision=zero,
                      fault=zero, rng=rng)
    metrics = {'x_velocity': zero, 'progress': info['progress']}
    return State(pipeline_state=data, obs=self._obs(data), reward=zero, done=zero,
                 metrics=metrics, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    prev = state.pipeline_state
    ctrl = jnp.clip(action.astype(jnp.float32), self.ctrl_low, self.ctrl_high)
    data = self.simulate(prev, ctrl)
    fault = physics_fault(data)
    # Roll a blown-up state back to the last finite one, so that nothing downstream
    # (renderer, replay, auto-reset) sees NaNs; `done` ends the episode anyway.
    data = jax.tree.map(lambda a, b: jnp.where(fault, a, b), prev, data)

    xy = data.qpos[:2]
    dx = xy[0] - state.info['xy'][0]
    fell = self._fallen(data) & ~fault
    success = (xy[0] >= self.course.goal_x) & ~fell & ~fault
    reward = self.config.forward_reward * dx - self.config.fall_penalty * fell
    done = fell | success | fault
    obs = sanitize(self._obs(data), fault)
    reward = sanitize(reward, fault)
    info = dict(state.info)
    info.update(stack_info(xy=xy, progress=self.course.progress(xy),
                           region=self.course.region_at(xy), success=success,
                           collision=fell, fault=fault))
    metrics = dict(state.metrics)  # keeps keys that wrappers add (brax's EvalWrapper)
    metrics.update(x_velocity=sanitize(dx / self.dt, fault).astype(jnp.float32),
                   progress=info['progress'])
    return state.replace(pipeline_state=data, obs=obs, reward=reward.astype(jnp.float32),
                         done=done.astype(jnp.float32), metrics=metrics, info=info)

  def observation(self, state: State):
    """The observation `step` gives for `state` (what a MetaEnv asks for once per
    meta-step when its low-level policies ignore observations)."""
    return sanitize(self._obs(state.pipeline_state), state.info['fault'] > 0)

  # -- helpers ----------------------------------------------------------------------

  # The torso pose comes from qpos, not xpos/xmat: after `mjx.step` those still hold
  # the kinematics of the substep's start.

  def torso_height(self, data) -> jax.Array:
    """Torso centre height above the ground under it, float32 ()."""
    return data.qpos[2] - self.course.ground_height(data.qpos[:2])

  def torso_rotation(self, data) -> jax.Array:
    """World-from-torso rotation matrix, float32 (3, 3)."""
    return quat_to_mat(data.qpos[3:7])

  def _fallen(self, data) -> jax.Array:
    up_z = self.torso_rotation(data)[2, 2]  # z of the torso's up axis
    too_low = self.torso_height(data) < self.config.fall_height
    tilted = up_z < math.cos(math.radians(self.config.max_tilt_deg))
    return too_low | tilted

  def foot_heights(self, data) -> jax.Array:
    """Height of each foot's lowest point above the ground under it, float32 (6,).

    (From the kinematics of the last substep's start, i.e. 5 ms old.)
    """
    pos = data.site_xpos[self.foot_site_ids]
    return pos[:, 2] - self.foot_radius - self.course.ground_height(pos[:, :2])

  def _obs(self, data):
    if self._renderer is not None:
      rgb, _ = self._renderer.render(data)
      return rgb
    rot = self.torso_rotation(data)
    vel_world = data.qvel[:3]
    obs = jnp.concatenate([
        data.qpos[7:], data.qvel[6:],
        -rot[2, :],  # gravity direction (world -z) in torso coordinates
        vel_world @ rot,  # linear velocity in torso coordinates
        data.qvel[3:6],  # free-joint angular velocity is already in the torso frame
        self.torso_height(data)[None],
    ])
    return obs.astype(jnp.float32)


def quat_to_mat(q: jax.Array) -> jax.Array:
  """Rotation matrix (3, 3) of a unit w-x-y-z quaternion (4,)."""
  w, x, y, z = q[0], q[1], q[2], q[3]
  return jnp.array([
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ])


def make_hexapod(course: str = 'terrain', **overrides) -> HexapodEnv:
  """Builds the hexapod env; `overrides` replace `HexapodConfig` fields."""
  return HexapodEnv(config_lib.build(HexapodConfig, {'course': course, **overrides}, 'hexapod'))


def gait_rollout(env: HexapodEnv, choose, plans: jax.Array, n_steps: int,
                 states: State | None = None, key: jax.Array | None = None):
  """Walks a batch of hexapods with the CPG gaits, the gait picked at every step.

  The oscillator state is carried across gait switches (as the meta-policy does).
  Runs on after `done` (the raw env does not stop), so traces cover all `n_steps`.

  Args:
    env: the env (unwrapped).
    choose: `choose(plan, t, state) -> int32 ()`, the gait (0 fast, 1 high) for one env
      at step `t` (int32) given its `plan` (one row of `plans`) and its `State`.
    plans: (B, ...) array, one plan per env.
    n_steps: control steps to run.
    states: optional batched initial `State`s (default: `env.reset` of split keys).
    key: PRNG key for the resets (default PRNGKey(0)).

  Returns:
    (final batched State, trace) where trace maps to (B, n_steps, ...) arrays:
    xy float32 (2,), torso_height, up_z (z of the torso's up axis), reward, done,
    success, collision, fault (float32), region, gait (int32), foot_height
    float32 (6,), targets float32 (18,), qpos float32 (25,), obs_finite bool.
  """
  policies = env.gait_policies()
  plans = jnp.asarray(plans)
  if states is None:
    key = jax.random.PRNGKey(0) if key is None else key
    states = jax.vmap(env.reset)(jax.random.split(key, plans.shape[0]))
  noise_key = jax.random.PRNGKey(0)  # the gaits ignore keys

  def one(plan, state):
    def body(carry, t):
      state, pstate = carry
      g = jnp.asarray(choose(plan, t, state), jnp.int32)
      action, pstate = cpg.switch_act(policies, g, pstate, state.obs, noise_key)
      state = env.step(state, action)
      data = state.pipeline_state
      rec = dict(xy=state.info['xy'], torso_height=env.torso_height(data),
                 up_z=env.torso_rotation(data)[2, 2], reward=state.reward, done=state.done,
                 success=state.info['success'], collision=state.info['collision'],
                 fault=state.info['fault'], region=state.info['region'], gait=g,
                 foot_height=env.foot_heights(data), targets=action, qpos=data.qpos,
                 obs_finite=jnp.isfinite(state.obs).all())
      return (state, pstate), rec

    g0 = jnp.asarray(choose(plan, 0, state), jnp.int32)
    pstate = jax.tree.map(lambda *xs: jnp.stack(xs)[g0], *[p.init(noise_key) for p in policies])
    (state, _), trace = jax.lax.scan(body, (state, pstate), jnp.arange(n_steps))
    return state, trace

  return jax.vmap(one)(plans, states)
