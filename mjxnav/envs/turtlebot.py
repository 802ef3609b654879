"""The Turtlebot-like differential-drive robot on a procedural course (MJX).

Actions (discrete, as in the paper), each held for one control period (0.2 s = 5
physics steps of 0.04 s) by the wheels' velocity servos:

  0 forward  both wheels at forward_speed / r             (0.25 m/s: 5 cm per step)
  1 left     an arc to the left: v = turn_speed, yaw rate +turn_rate
  2 right    the mirror image

Turns steer forward along an arc of radius turn_speed / turn_rate (0.08 m, the inner
wheel nearly stopped), never in place, and forward is the faster action.

Reward (`reward='paper'`): +5 for forward, +1 for a turn, and -200 instead on the step
that collides. Collision = the LIDAR's minimum range below `collision_distance`
(computed exactly, as the distance from the LIDAR site to the nearest wall footprint:
the minimum over an ideal scan). `reward='progress'`: `progress_scale` per metre gained
along the centreline (negative when going back), and -200 on collision.

Episodes end (done) on collision (terminal), on reaching the goal (success), and on a
physics fault; the time limit is brax's EpisodeWrapper (truncation; `episode_length`).
Reaching the goal ends the episode but, by default (`goal_bootstraps`), is not a
terminal state for value learning: the paper's reward pays for driving, so a terminal
goal would teach the robot to avoid it (see shared FINDINGS). The env reports this in
`info['end_bootstraps']`, which `mjxnav.envs.wrappers.EpisodeWrapper` folds into
`info['truncation']`.

Observations (`obs`): 'rgb' uint8 (H, W, 3) from the robot's camera, 'gray' uint8
(H, W, 1), or 'lidar' float32 (n_rays,) ranges in metres; `frame_stack` > 1 stacks the
last k frames along the last axis (oldest first).

Actions outside {0, 1, 2} raise outside jit; inside jit they are clipped.

Layouts as data (`layout_pad`): envs of one course built with the same pad (e.g.
`arena.common_padding` of their seeds) have arrays of the same shapes, so one
compiled function can run any of them: `env.layout_arrays()` gives a layout's
(course grid and walls, wall positions in the MJX model, renderer tables, start
poses), and `with env.use_layout(arrays):` traces the env on those instead of its own
(`evaluation.make_evaluator(..., layouts=True)`). `layout_pool` (`LayoutPoolEnv`) draws one
layout of several per episode, e.g. to train across layouts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import arena
from mjxnav import config as config_lib
from mjxnav._mjx import mujoco, mjx
from mjxnav.envs import base
from mjxnav.errors import ConfigError, unknown
from mjxnav.renderer import METHODS, SHADINGS, Renderer

MODEL_PATH = os.path.join(os.path.dirname(os.path.dirname(__file__)), 'models', 'turtlebot.xml')
WHEEL_RADIUS = 0.033
WHEEL_SEPARATION = 0.160
WHEEL_CTRL_LIMIT = 8.0  # rad/s: the wheel actuators' ctrlrange in models/turtlebot.xml

FORWARD, LEFT, RIGHT = 0, 1, 2
ACTION_NAMES = ('forward', 'left', 'right')

# Default time limits: about twice what a clean run needs. The long training courses
# keep their short versions' limits: they are driven from random starts, and a limit
# truncates (bootstraps) rather than ends the value.
EPISODE_LENGTHS = {'env1': 400, 'env2': 500, 'env1-long': 400, 'env2-long': 500,
                   'compound': 1000, 'compound-brick': 1000, 'compound-dark': 1000,
                   'tiny': 120, 'tiny-compound': 320, 'tiny-compound-brick': 320,
                   'tiny-compound-dark': 320, 'dynamic': 800,
                   'tiny-dynamic': 200}


@dataclasses.dataclass(frozen=True)
class TurtlebotConfig(config_lib.Validated):
  """Static configuration of a Turtlebot env (changing it recompiles).

  Each field declares what it allows (`config.field`), checked on construction with
  the rules between fields (`_check`): a bad value is a one-line `ConfigError`.
  """
  course: str = 'env1'  # a key of arena.COURSES (checked in `_check`: courses can be added)
  course_seed: int = config_lib.field(0, ge=0)
  obs: Literal['rgb', 'gray', 'lidar'] = 'rgb'
  width: int = config_lib.field(64, ge=1)   # camera pixels
  height: int = config_lib.field(48, ge=1)
  frame_stack: int = config_lib.field(1, ge=1)
  lidar_rays: int = config_lib.field(360, ge=1)
  lidar_max_range: float = config_lib.field(3.5, gt=0.0)  # m
  lidar_min_range: float = config_lib.field(0.12, ge=0.0)  # m
  reward: Literal['paper', 'progress'] = 'paper'
  # Reward per metre along the centreline ('progress').
  progress_scale: float = config_lib.field(100.0, gt=0.0)
  collision_penalty: float = config_lib.field(-200.0, le=0.0)  # the reward of a collision
  goal_bootstraps: bool = True
  forward_speed: float = config_lib.field(0.25, gt=0.0)  # m/s
  turn_speed: float = config_lib.field(0.1, gt=0.0)  # m/s of the base along the arc
  turn_rate: float = config_lib.field(1.25, gt=0.0)  # rad/s
  n_substeps: int = config_lib.field(5, ge=1)
  collision_distance: float = config_lib.field(0.12, gt=0.0)  # m, from the LIDAR site
  # Start in any cell of the first fraction of the path.
  random_start_fraction: float = config_lib.field(0.0, ge=0.0, le=1.0)
  # Uniform start jitter: m along and across the corridor, rad of yaw.
  start_jitter_xy: float = config_lib.field(0.04, ge=0.0)
  start_jitter_yaw: float = config_lib.field(0.2, ge=0.0)
  episode_length: int = config_lib.field(0, ge=0)  # 0: the course's default (EPISODE_LENGTHS)
  render_method: str = config_lib.field('auto', choices=METHODS)
  # Renderer.build's shading: 'auto', 'xla' or 'pallas'.
  render_shading: str = config_lib.field('auto', choices=SHADINGS)
  # () or (grid x, grid y, walls): the course at these sizes (`arena.LayoutPadding`),
  # so that layouts padded alike share compilations (`TurtlebotEnv.use_layout`).
  layout_pad: tuple[int, ...] = config_lib.field((), ge=1)
  # Course seeds: each episode on one of these layouts, drawn at reset (`LayoutPoolEnv`;
  # e.g. to train across layouts). The env's own layout is then the pool's first.
  layout_pool: tuple[int, ...] = config_lib.field((), ge=0)

  def _check(self) -> None:
    """The rules between fields (each field's own range is declared beside it)."""
    if self.course not in arena.COURSES:
      raise unknown('course', self.course, arena.COURSES)
    if len(set(self.layout_pool)) != len(self.layout_pool):
      raise ConfigError(f'layout_pool must hold distinct course seeds >= 0, got '
                        f'{tuple(self.layout_pool)}')
    if self.layout_pad and len(self.layout_pad) != 3:
      raise ConfigError('layout_pad must be () or three positive integers (grid x, grid y, '
                        f'walls), got {tuple(self.layout_pad)}')
    if self.lidar_min_range >= self.lidar_max_range:
      raise ConfigError(f'lidar_min_range ({self.lidar_min_range}) must be below '
                        f'lidar_max_range ({self.lidar_max_range})')
    if not self.episode_length and self.course not in EPISODE_LENGTHS:
      raise ConfigError(f'course {self.course!r} has no default episode length '
                        '(EPISODE_LENGTHS): set episode_length')
    if self.turn_speed / self.turn_rate < WHEEL_SEPARATION / 2 - 1e-9:
      raise ConfigError('turn_speed / turn_rate below half the wheel separation would '
                        'spin the inner wheel backwards; turns must be forward arcs')
    if self.turn_speed >= self.forward_speed:
      raise ConfigError('forward_speed must exceed turn_speed (as in the paper)')
    # The wheels' actuators clamp their command (models/turtlebot.xml's ctrlrange): a
    # faster command would drive slower than configured, and everything computed from
    # the configured speeds (meta-step distances, dead reckoning) would be off.
    fastest = max(np.abs(wheel_speeds(self.forward_speed, 0.0)).max(),
                  np.abs(wheel_speeds(self.turn_speed, self.turn_rate)).max())
    if fastest > WHEEL_CTRL_LIMIT + 1e-9:
      raise ConfigError(f'forward_speed / turn_speed + turn_rate ask a wheel for {fastest:.2f} '
                        f'rad/s, over its actuator limit of {WHEEL_CTRL_LIMIT} rad/s (at most '
                        f'{WHEEL_CTRL_LIMIT * WHEEL_RADIUS:.3f} m/s straight ahead)')

  def validate(self) -> 'TurtlebotConfig':
    """Checks the config again (it is checked when made) and returns it."""
    config_lib.validate(self)
    self._check()
    return self


def wheel_speeds(v: float, w: float) -> np.ndarray:
  """Wheel angular speeds (left, right) in rad/s for base speed v and yaw rate w."""
  return np.array([v - w * WHEEL_SEPARATION / 2, v + w * WHEEL_SEPARATION / 2]) / WHEEL_RADIUS


def build_model(course: arena.Course) -> mujoco.MjModel:
  """The Turtlebot (at the origin) with the course's floor, walls and lights."""
  spec = mujoco.MjSpec.from_file(MODEL_PATH)
  spec.modelname = f'turtlebot_{course.spec.name}_{course.seed}'
  spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
  spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
  course.add_to_spec(spec)
  return spec.compile()


def _settled_pose(mj_model: mujoco.MjModel) -> tuple[jax.Array, jax.Array]:
  """qpos of the robot at rest on the floor (C MuJoCo, 2 s), and its base quaternion.

  Resets start from this pose so that episodes do not begin with the contacts
  settling (a 1-2 cm bounce at 0.04 s steps).
  """
  d = mujoco.MjData(mj_model)
  for _ in range(int(2.0 / mj_model.opt.timestep)):
    mujoco.mj_step(mj_model, d)
  qpos = np.array(mj_model.qpos0)
  qpos[2:7] = d.qpos[2:7]
  qpos[:2] = 0.0
  return jnp.asarray(qpos, jnp.float32), jnp.asarray(d.qpos[3:7], jnp.float32)


class TurtlebotEnv(base.MjxEnv):
  """A brax-style MJX env of the Turtlebot on one course. See the module docstring."""
  # Whether `use_layout` can run this env on another layout's arrays (a subclass that
  # places scene objects from the layout cannot).
  layouts_as_data = True

  def __init__(self, config: TurtlebotConfig = TurtlebotConfig()):
    self.config = config
    self.course = arena.make_course(config.course, config.course_seed,
                                    tuple(config.layout_pad) or None)
    self.scene = self._scene_layout(self.course)
    mj_model = self._build_model(self.course, self.scene)
    super().__init__(mj_model, config.n_substeps)
    c = config
    self.episode_length = c.episode_length or EPISODE_LENGTHS[c.course]
    self.num_actions = 3
    self._wheels = jnp.asarray(np.stack([
        wheel_speeds(c.forward_speed, 0.0),
        wheel_speeds(c.turn_speed, c.turn_rate),
        wheel_speeds(c.turn_speed, -c.turn_rate)]), jnp.float32)
    self._action_reward = jnp.array([5.0, 1.0, 1.0], jnp.float32)
    self._site = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, 'lidar')
    self._base_body = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, 'base')
    self._renderer = self._make_renderer(mj_model)
    self._start_xy, self._start_yaw = self._start_poses(self.course, self.scene)
    self._qpos0, self._quat0 = _settled_pose(mj_model)

  def _make_renderer(self, mj_model: mujoco.MjModel):
    c = self.config
    if c.obs in ('rgb', 'gray'):
      return Renderer.build(mj_model, 'front', c.width, c.height, method=c.render_method,
                            exclude_bodies=('base',), shading=c.render_shading)
    # The LIDAR casts densely; a small camera serves `render` views of a LIDAR env.
    return Renderer.build(mj_model, 'front', 8, 6, method=c.render_method,
                          exclude_bodies=('base',))

  def _start_poses(self, course: arena.Course, scene) -> tuple[jax.Array, jax.Array]:
    """Start positions (S, 2) and headings (S,) of the cells a reset may start in."""
    c = self.config
    n_start = max(1, int(np.floor(c.random_start_fraction * (course.n - 2))) + 1)
    poses = [course.start_pose(k) for k in self._start_cells(course, n_start, scene)]
    return (jnp.asarray(np.array([p[0] for p in poses]), jnp.float32),
            jnp.asarray(np.array([p[1] for p in poses]), jnp.float32))

  # ------------------------------------------------------------- layouts as data
  def layout_arrays(self) -> dict[str, Any]:
    """This env's layout as a pytree (see the module docstring): the same structure
    and shapes for every layout of its course built with the same `layout_pad`; stack
    several (`jax.tree.map(np.stack, ...)`) to index one inside a compiled function."""
    self._check_layouts_as_data()
    return self._layout_arrays()

  def _layout_arrays(self) -> dict[str, Any]:
    return {'course': dict(self.course.arrays), 'geom_pos': self.mjx_model.geom_pos,
            'renderer': self._renderer, 'start_xy': self._start_xy,
            'start_yaw': self._start_yaw, 'scene': self.scene}

  def layout_arrays_of(self, course_seed: int) -> dict[str, Any]:
    """`layout_arrays()` of layout `course_seed` of this env's course at its pad, as an
    env built for it has them, without building that env (no MJX model, no settling:
    the walls are all that differ, and they take no part in physics)."""
    self._check_layouts_as_data()
    return self._other_layout(course_seed)

  def _other_layout(self, course_seed: int) -> dict[str, Any]:
    c = self.config
    course = arena.make_course(c.course, course_seed, tuple(c.layout_pad))
    scene = self._scene_layout(course)
    mj_model = self._build_model(course, scene)
    start_xy, start_yaw = self._start_poses(course, scene)
    return {'course': dict(course.arrays),
            'geom_pos': jnp.asarray(mj_model.geom_pos, self.mjx_model.geom_pos.dtype),
            'renderer': self._make_renderer(mj_model), 'start_xy': start_xy,
            'start_yaw': start_yaw, 'scene': scene}

  @contextlib.contextmanager
  def use_layout(self, arrays: dict[str, Any]):
    """Within the block, this env (and whatever reads its course, e.g. the
    look-ahead switcher of `mjxnav.baselines`) runs on `arrays` (`layout_arrays()` of an env of another
    layout padded alike; traced values inside jit). The layouts share physics: walls
    take no part in contact, so only the static geoms' positions change."""
    self._check_layouts_as_data()
    with self._swap_layout(arrays):
      yield self

  @contextlib.contextmanager
  def _swap_layout(self, arrays: dict[str, Any], check: bool = True):
    own = self._layout_arrays() if check else None
    if check and (jax.tree.structure(arrays) != jax.tree.structure(own) or any(
        jnp.shape(a) != jnp.shape(b) for a, b in zip(jax.tree.leaves(arrays), jax.tree.leaves(own)))):
      raise ConfigError('use_layout needs the layout_arrays() of an env of the same course, '
                        'config and layout_pad (shapes or renderer configuration differ)')
    saved = (self.course.arrays, self.mjx_model, self._renderer, self._start_xy,
             self._start_yaw, self.scene)
    self.course.arrays = arrays['course']
    self.mjx_model = self.mjx_model.replace(geom_pos=arrays['geom_pos'])
    self._renderer = arrays['renderer']
    self._start_xy, self._start_yaw = arrays['start_xy'], arrays['start_yaw']
    self.scene = arrays['scene']
    try:
      yield self
    finally:
      (self.course.arrays, self.mjx_model, self._renderer, self._start_xy,
       self._start_yaw, self.scene) = saved

  def _check_layouts_as_data(self):
    if not self.config.layout_pad:
      raise ConfigError('layouts as data need an env built with layout_pad (e.g. '
                        'arena.common_padding(course, seeds).as_tuple())')
    if not self.layouts_as_data:
      raise ConfigError(f'{type(self).__name__} is a pool of layouts already; build the '
                        'env without layout_pool to run layouts as data')

  def meta_step_distance(self, n_steps: int) -> float:
    """How far N steps of driving forward go (metres): 5 cm a step by default."""
    return float(n_steps * self.config.forward_speed * self.dt)

  # ------------------------------------------------------------------ brax API
  @property
  def observation_size(self):
    return base.observation_spec(self).shape

  @property
  def action_size(self) -> int:
    return 1

  @property
  def renderer(self):
    return self._renderer

  def reset(self, rng: jax.Array) -> base.State:
    rng_in = rng
    rng, k_cell, k_xy, k_yaw = jax.random.split(rng, 4)
    c = self.config
    cell = jax.random.randint(k_cell, (), 0, self._start_xy.shape[0])
    yaw0 = self._start_yaw[cell]
    jitter = jax.random.uniform(k_xy, (2,), minval=-c.start_jitter_xy, maxval=c.start_jitter_xy)
    fwd = jnp.stack([jnp.cos(yaw0), jnp.sin(yaw0)])
    left = jnp.stack([-jnp.sin(yaw0), jnp.cos(yaw0)])
    xy = self._start_xy[cell] + jitter[0] * fwd + jitter[1] * left
    yaw = yaw0 + jax.random.uniform(k_yaw, (), minval=-c.start_jitter_yaw, maxval=c.start_jitter_yaw)
    qpos = self._qpos0.at[:2].set(xy).at[3:7].set(base.quat_mul(base.yaw_quat(yaw), self._quat0))
    mocap_pos, scene_info = self._scene_reset(rng_in)
    data = self.make_data(qpos, mocap_pos=mocap_pos)
    frame = self._frame(data)
    obs = jnp.concatenate([frame] * c.frame_stack, axis=-1) if c.frame_stack > 1 else frame
    zero = jnp.zeros((), jnp.float32)
    info = base.stack_info(
        xy=xy, progress=self.course.progress(xy), region=self.course.region_at(xy),
        success=zero, collision=zero, fault=zero, end_bootstraps=zero,
        min_range=self._min_range(data), rng=rng)
    info.update(scene_info)
    metrics = {'success': zero, 'collision': zero, 'fault': zero}
    return base.State(data, obs, zero, zero, metrics, info)

  def step(self, state: base.State, action: jax.Array) -> base.State:
    c = self.config
    if not isinstance(action, jax.core.Tracer):
      a = np.asarray(action)
      if a.shape != () or not np.issubdtype(a.dtype, np.integer) or not 0 <= int(a) < 3:
        raise ConfigError(f'action must be an integer scalar in {{0, 1, 2}}, got {action!r}')
    action = jnp.clip(jnp.asarray(action, jnp.int32), 0, 2)
    data = self.simulate(state.pipeline_state, self._wheels[action])
    fault = base.physics_fault(data)
    xy = data.qpos[:2]
    min_range = self._min_range(data)
    collision = (min_range < c.collision_distance) & ~fault
    progress = self.course.progress(xy)
    success = (progress >= 1.0) & ~collision & ~fault
    if c.reward == 'paper':
      reward = self._action_reward[action]
    else:
      reward = c.progress_scale * self.course.length * (progress - state.info['progress'])
    reward = jnp.where(collision, c.collision_penalty, reward)
    done = collision | success | fault
    frame = self._frame(data)
    if c.frame_stack > 1:
      ch = frame.shape[-1]
      obs = jnp.concatenate([state.obs[..., ch:], frame], axis=-1)
    else:
      obs = frame
    f = fault.astype(jnp.float32)
    own = base.stack_info(
        xy=xy, progress=progress, region=self.course.region_at(xy), success=success,
        collision=collision, fault=fault,
        end_bootstraps=success & c.goal_bootstraps, min_range=min_range)
    # Only this step's own entries: the wrappers' (brax's episode counters, passed
    # through) must survive a fault, or the faulted episode is logged as return 0.
    info = dict(state.info) | base.sanitize(own, fault) | {'rng': state.info['rng'], 'fault': f}
    obs = base.sanitize(obs, fault)
    metrics = {'success': success.astype(jnp.float32),
               'collision': collision.astype(jnp.float32), 'fault': f}
    return state.replace(pipeline_state=data, obs=obs,
                         reward=base.sanitize(reward.astype(jnp.float32), fault),
                         done=done.astype(jnp.float32), metrics=metrics, info=info)

  def scripted_action(self, state: base.State, lookahead: float = 0.3,
                      tolerance: float = 0.15) -> jax.Array:
    """A privileged centreline follower: int32 action for one (unbatched) state.

    Pure pursuit: aims at the centreline point `lookahead` metres ahead of the robot's
    own progress, and turns when the heading error exceeds `tolerance` (rad). It uses
    the true pose: a reference controller for tests and demos, not a learned behaviour.
    """
    data = state.pipeline_state
    xy = data.qpos[:2]
    yaw = base.quat_yaw(data.qpos[3:7])
    target = self.course.centreline_point(self.course.progress(xy) * self.course.length + lookahead)
    delta = target - xy
    err = jnp.arctan2(delta[1], delta[0]) - yaw
    err = jnp.arctan2(jnp.sin(err), jnp.cos(err))
    return jnp.where(err > tolerance, LEFT, jnp.where(err < -tolerance, RIGHT, FORWARD)).astype(jnp.int32)

  # ------------------------------------------------------- hooks for subclasses
  # The plain Turtlebot has a static scene; `mjxnav.envs.dynamic` adds obstacles
  # through these methods (its step sets `mocap_pos` before calling this step).
  def _scene_layout(self, course: arena.Course) -> Any:
    """What the scene adds to a layout of the course, as a pytree of arrays of the
    same shapes on every layout (`self.scene`; swapped with the layout by
    `use_layout` and the layout pool): None here, the obstacles' placement in
    `mjxnav.envs.dynamic`."""
    del course
    return None

  def _build_model(self, course: arena.Course, scene: Any) -> mujoco.MjModel:
    """The MuJoCo model of robot and course (and `scene`, `_scene_layout`'s)."""
    del scene
    return build_model(course)

  def _start_cells(self, course: arena.Course, n_start: int, scene: Any) -> list[int]:
    """The `n_start` cells a random start may begin in (the first of the path): as
    many on every layout of the course, so that a pool's start tables stack."""
    del course, scene
    return list(range(n_start))

  def _scene_reset(self, rng: jax.Array) -> tuple[jax.Array | None, dict]:
    """Per-episode scene: (mocap_pos at time 0 or None, extra `info` entries).

    `rng` is the key given to `reset`; the Turtlebot draws nothing from it (its own
    splits of that key stay as they were).
    """
    del rng
    return None, {}

  # ------------------------------------------------------------------ sensing
  def _min_range(self, data: mjx.Data) -> jax.Array:
    """Exact minimum range of an ideal scan: distance from the LIDAR site to the
    nearest obstacle footprint (here the walls)."""
    return self.course.wall_distance(data.site_xpos[self._site, :2])

  def _frame(self, data: mjx.Data) -> jax.Array:
    c = self.config
    if c.obs == 'lidar':
      return self._renderer.lidar(data, self._site, n_rays=c.lidar_rays,
                                  max_range=c.lidar_max_range,
                                  min_range=c.lidar_min_range).astype(jnp.float32)
    rgb, _ = self._renderer.render(data)
    if c.obs == 'gray':
      w = jnp.array([0.299, 0.587, 0.114], jnp.float32)
      gray = jnp.sum(rgb.astype(jnp.float32) * w, axis=-1, keepdims=True)
      return jnp.clip(jnp.round(gray), 0, 255).astype(jnp.uint8)
    return rgb




class LayoutPool:
  """A Turtlebot env (this mixin's next base) on a pool of layouts of its course
  (`config.layout_pool`): each `reset` draws one uniformly (from a split of its key;
  `info['layout']`, int32 index into the pool) and the episode's steps run on it. Every layout is built at one pad
  (`arena.padding_for` of the pool, unless `layout_pad` is given) and the pool's tables
  are stacked, so one compiled step serves them all. In training an env slot restarts
  from its latest reset: a learner with `DQNConfig.fresh_starts` draws new ones (a new
  layout) every chunk.

  The env itself (its `course`, `mj_model`; the look-ahead switcher outside a step) is
  the pool's first layout. The stacked tables are constants of the compiled step: the
  renderer's 2D textures are kept once per layout in one array (about 1 MB a layout on
  the compound course) and indexed by offset, not copied per env. The Pallas shading
  (the GPU's default) then gets per-env tables, batched: on the CPU, interpreted, its
  frames equal the XLA shading's (2026-12-21); not yet run on a GPU. The scene's
  placements (`_scene_layout`, e.g. the dynamic obstacles) are stacked with the rest.
  """
  layouts_as_data = False  # it already is a set of layouts

  def __init__(self, config):
    pool = tuple(int(s) for s in config.layout_pool)
    if not pool:
      raise ConfigError('LayoutPoolEnv needs a layout_pool (course seeds)')
    pad = tuple(config.layout_pad)
    if not pad:
      pads = [arena.padding_for(config.course, s) for s in pool]
      pad = (max(p.grid_shape[0] for p in pads), max(p.grid_shape[1] for p in pads),
             max(p.n_walls for p in pads))
    super().__init__(dataclasses.replace(config, course_seed=pool[0], layout_pad=pad, layout_pool=()))
    tables = [self._layout_arrays()] + [self._other_layout(s) for s in pool[1:]]
    # 2D textures: every layout's in one array, each layout's renderer pointing at its
    # block by offset (a gather per env of whole texture arrays would copy them per step).
    n_texels = int(tables[0]['renderer'].scene.textures.texels.shape[0])
    self._texels = jnp.concatenate([t['renderer'].scene.textures.texels for t in tables])
    for i, t in enumerate(tables):
      r = t['renderer']
      tex = r.scene.textures.replace(texels=r.scene.textures.texels[:0],
                                     info=r.scene.textures.info.at[..., 0].add(i * n_texels))
      t['renderer'] = r.replace(scene=r.scene.replace(textures=tex))
    self._pool = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *tables)
    self.config = dataclasses.replace(config, course_seed=pool[0], layout_pad=pad)
    self.pool = pool

  @property
  def table_bytes(self) -> int:
    """Bytes of the pool's stacked tables (the compiled step's constants): every
    layout's arrays once, textures included (docs/PERFORMANCE.md, layout pools)."""
    return sum(int(x.nbytes) for x in jax.tree.leaves(self._pool)) + int(self._texels.nbytes)

  def _pool_layout(self, index):
    arrays = jax.tree.map(lambda x: x[index], self._pool)
    r = arrays['renderer']
    tex = r.scene.textures.replace(texels=self._texels)
    return {**arrays, 'renderer': r.replace(scene=r.scene.replace(textures=tex))}

  def reset(self, rng: jax.Array) -> base.State:
    k_layout, rng = jax.random.split(rng)
    index = jax.random.randint(k_layout, (), 0, len(self.pool))
    with self._swap_layout(self._pool_layout(index), check=False):
      state = super().reset(rng)
    return state.replace(info={**state.info, 'layout': index.astype(jnp.int32)})

  def step(self, state: base.State, action: jax.Array) -> base.State:
    with self._swap_layout(self._pool_layout(state.info['layout']), check=False):
      return super().step(state, action)


class LayoutPoolEnv(LayoutPool, TurtlebotEnv):
  """The plain Turtlebot on a pool of layouts (`LayoutPool`)."""


def make_turtlebot(**overrides) -> TurtlebotEnv:
  """Builds a Turtlebot env; keyword arguments override `TurtlebotConfig` fields
  (with a `layout_pool`, a `LayoutPoolEnv`)."""
  config = config_lib.build(TurtlebotConfig, overrides, 'Turtlebot')
  return LayoutPoolEnv(config) if config.layout_pool else TurtlebotEnv(config)
