"""The Turtlebot among static and moving obstacles, from its LIDAR (the paper's third task).

`turtlebot-dynamic` is the Turtlebot env (`mjxnav.envs.turtlebot`: the same robot,
actions, physics, rewards, termination and info) on a wider course (`arena`'s 'dynamic':
1 m cells, long straights) with obstacles placed at straight cells of the corridor:

  moving  square boxes (0.15 m, as tall as the walls) sliding back and forth ACROSS the
          corridor at constant speed, each with a per-episode random speed and phase;
  static  the same boxes standing still beside the centreline (alternating sides), to
          be driven around.

Obstacles are mocap bodies (z-aligned boxes, so the camera's columns method sees them
too), driven kinematically. Obstacle k's centre at time t (seconds since the reset) is

    p_k(t) = c_k + u_k * (b_k + A_k * tri(phase_k + speed_k * t / (4 A_k)))
    tri(s) = 1 - 4 |frac(s) - 1/2|            (-1 at s = 0, +1 at s = 1/2)

with c_k the cell centre, u_k the unit vector across the corridor (to the left of the
path's direction), b_k the static offset (0 for moving boxes), A_k the sweep amplitude
(0 for static boxes): a moving box goes from -A to +A and back at `speed` m/s, period
4A / speed. `speed_k ~ U[speed_min, speed_max]` and `phase_k ~ U[0, 1)` are drawn in
`reset` from its key (a `fold_in` of it, so the robot's start draws are those of the
Turtlebot) and kept in `info`; positions are a pure function of (t, speed, phase), so
an episode is deterministic for a given key. After step j (j = `info['step_count']`)
the boxes stand at p(j * dt): `step` sets `mocap_pos` before the physics substeps, so
the kinematics of the step (what the LIDAR sees, `geom_xpos`) have them there.

Layouts: the obstacles' cells come from the layout's path (`ObstacleLayout.build`), so
each course seed has its own. They are part of the layout's data (`_scene_layout`): an
env built with `layout_pad` runs other layouts with their obstacles in one compilation
(`use_layout`, as the plain Turtlebot does; an evaluation sweep over held-out layouts),
and `layout_pool` (`DynamicPoolEnv`) draws a layout and its obstacles per episode, to
train across them.

Collision, as for the Turtlebot: the exact minimum range of an ideal scan, i.e. the
distance from the LIDAR site to the nearest wall OR obstacle footprint, below
`collision_distance` ends the episode with `collision_penalty` (-200). Walls and
obstacles take no part in physics contacts (contype = conaffinity = 0): only the robot
touches the floor, so collisions are geometric, never physical.

Observation: LIDAR (`obs='lidar'`, 360 rays) with `frame_stack` scans (default 2)
concatenated into one float32 vector (frame_stack * lidar_rays,), oldest scan first,
newest last (the DQN's MLP torso takes rank-1 obs; the difference of the two scans shows
the motion). The camera is still built (`env.renderer`, or `obs='rgb'`).

Reward: 'progress' by default (`progress_scale`=20 per metre along the centreline,
290 for the whole 14.5 m course; -200 on a collision): the paper's per-step reward pays
for surviving, and circling in place forever would out-earn reaching the goal. Time
limit 800 steps (160 s; a clean run without waiting takes ~290).

Low-level behaviours (`mjxnav.baselines.named_policies(env)`: scripted, from the LIDAR
scan and the policy's own dead-reckoned heading; `baselines.DrivePolicy`, `YieldPolicy`):
  drive   follow the corridor: steer toward the most open direction ahead (the
          direction a robot-wide disc can travel furthest), forward when aligned;
  yield   wait: with no stop or reverse action, circle in place on turn arcs (a loop
          of 0.16 m diameter every 5 s) on the side with more room, until switched.
The hand-crafted switcher (`baselines.threat_selector`): yield while a threatening
moving box is within
`yield_distance` metres of the LIDAR site (`info['threat_distance']`, privileged: a box
not yet reached that is in the robot's line across the corridor or moving toward it),
else drive.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import arena
from mjxnav import config as config_lib
from mjxnav._mjx import mujoco, mjx
from mjxnav.envs import base, turtlebot
from mjxnav.errors import ConfigError

# `info['threat_distance']` when no moving obstacle threatens (metres; > any range).
NO_OBSTACLE = 100.0
# The reset key is folded with this to draw the obstacles (the robot uses its splits).
_OBSTACLE_STREAM = 0x0B57AC1E
# Heading change of one turn action over the commanded turn_rate x dt, measured in MJX
# (tests/test_dynamic.py): 0.2343 rad per 0.2 s step on sustained arcs vs 0.25 commanded
# (servo lag and tyre slip; the first step of an arc turns less, the step after more).
TURN_EFFICIENCY = 0.937


@dataclasses.dataclass(frozen=True)
class DynamicConfig(turtlebot.TurtlebotConfig):
  """`TurtlebotConfig` with other defaults and the obstacles' layout and motion (each
  field's range declared beside it, the rules between fields in `_check`)."""
  course: str = 'dynamic'
  obs: Literal['rgb', 'gray', 'lidar'] = 'lidar'
  frame_stack: int = config_lib.field(2, ge=1)
  reward: Literal['paper', 'progress'] = 'progress'
  progress_scale: float = config_lib.field(20.0, gt=0.0)
  n_moving: int = config_lib.field(3, ge=0)  # boxes sliding across the corridor
  n_static: int = config_lib.field(2, ge=0)  # boxes standing beside the centreline
  obstacle_size: float = config_lib.field(0.15, gt=0.0)  # m, side of the square footprint
  # m, half the sweep (from the centreline)
  moving_amplitude: float = config_lib.field(0.36, gt=0.0)
  static_offset: float = config_lib.field(0.22, ge=0.0)  # m, from the centreline (alternating)
  speed_min: float = config_lib.field(0.04, gt=0.0)  # m/s
  speed_max: float = config_lib.field(0.12, gt=0.0)  # m/s (the robot drives at 0.25)
  yield_distance: float = config_lib.field(0.5, gt=0.0)  # m, the hand-crafted switcher's threshold

  def _check(self) -> None:
    super()._check()
    spec = arena.COURSES[self.course]
    free = spec.cell_size / 2 - spec.wall_thickness / 2  # centreline to wall surface
    h = self.obstacle_size / 2
    if self.obstacle_size >= spec.cell_size:
      raise ConfigError(f'obstacle_size must be in (0, {spec.cell_size}) m on course '
                        f'{self.course!r}, got {self.obstacle_size}')
    if self.speed_min > self.speed_max:
      raise ConfigError(f'speed_min ({self.speed_min}) must not exceed speed_max '
                        f'({self.speed_max}) (m/s)')
    if self.n_moving and self.moving_amplitude > free - h + 1e-9:
      raise ConfigError(f'moving_amplitude must be in (0, {free - h:.3f}] m on course '
                        f'{self.course!r} (the box must stay between the walls), got '
                        f'{self.moving_amplitude}')
    if self.n_static and self.static_offset > free - h + 1e-9:
      raise ConfigError(f'static_offset must be in [0, {free - h:.3f}] m on course '
                        f'{self.course!r}, got {self.static_offset}')


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=['cell', 'centre', 'across', 'offset', 'amplitude', 'moving',
                                'arc'],
                   meta_fields=['half', 'height'])
@dataclasses.dataclass(frozen=True)
class ObstacleLayout:
  """Where the obstacles are on one layout: numpy as built (fixed per layout and
  config), a pytree whose arrays have the same shapes on every layout of a course, so
  that a layout's obstacles can be data (traced, inside `use_layout` or a layout pool).

  Attributes (K obstacles, moving ones first along the path order of their cells):
    cell: int (K,) path index of each obstacle's cell; centre: float (K, 2) its centre;
    across: float (K, 2) unit vector across the corridor (left of the path direction);
    offset: float (K,) static offset along `across` (0 for moving boxes);
    amplitude: float (K,) sweep amplitude (0 for static boxes); moving: bool (K,);
    arc: float (K,) arc length of the cell centre along the centreline (m);
    half: float half side of the footprints; height: float box height (m).
  """
  cell: np.ndarray
  centre: np.ndarray
  across: np.ndarray
  offset: np.ndarray
  amplitude: np.ndarray
  moving: np.ndarray
  arc: np.ndarray
  half: float
  height: float

  @property
  def count(self) -> int:
    return int(np.shape(self.cell)[0])

  @classmethod
  def build(cls, course: arena.Course, c: DynamicConfig) -> 'ObstacleLayout':
    """Obstacles at straight cells (both neighbours in line), never in the first two
    cells or the last two, at least two cells apart, spread along the path;
    moving and static boxes alternate (moving first) while both remain."""
    want = c.n_moving + c.n_static
    straight = [k for k in range(2, course.n - 2)
                if np.all(course.cells[k + 1] - course.cells[k] == course.cells[k] - course.cells[k - 1])]
    # The most cells two apart (greedy from the start is optimal on a line), then an
    # even subsample of them.
    spaced = []
    for k in straight:
      if not spaced or k - spaced[-1] >= 2:
        spaced.append(k)
    if want > len(spaced):
      raise ConfigError(f'course {c.course!r} (seed {course.seed}) has room for '
                        f'{len(spaced)} obstacles at straight cells two apart, not {want}; '
                        'lower n_moving/n_static or use another layout')
    cells = [spaced[int(i)] for i in np.round(np.linspace(0, len(spaced) - 1, want))] \
        if want else []
    cells = sorted(cells)
    kinds = []
    m, s = c.n_moving, c.n_static
    while m or s:
      if m and (not kinds or kinds[-1] == 'static' or not s):
        kinds.append('moving')
        m -= 1
      else:
        kinds.append('static')
        s -= 1
    order = [i for i, k in enumerate(kinds) if k == 'moving'] + \
        [i for i, k in enumerate(kinds) if k == 'static']
    cells = [cells[i] for i in order]
    moving = np.array([kinds[i] == 'moving' for i in order], bool)
    centre = course.centres[cells].reshape(-1, 2) if cells else np.zeros((0, 2))
    d = (course.cells[np.array(cells, int) + 1] - course.cells[np.array(cells, int)]
         if cells else np.zeros((0, 2)))
    across = np.stack([-d[:, 1], d[:, 0]], -1).astype(np.float64).reshape(-1, 2)
    side = np.array([1.0 if j % 2 == 0 else -1.0 for j in range(int((~moving).sum()))])
    offset = np.zeros(len(cells))
    offset[~moving] = side * c.static_offset
    amplitude = np.where(moving, c.moving_amplitude, 0.0)
    arc = np.array(cells, np.float64) * course.spec.cell_size
    return cls(cell=np.array(cells, int), centre=centre, across=across, offset=offset,
               amplitude=amplitude, moving=moving, arc=arc, half=c.obstacle_size / 2,
               height=course.spec.wall_height)

  def add_to_spec(self, spec: mujoco.MjSpec) -> None:
    """One mocap body per obstacle (`obstacle{k}`), a box without contacts."""
    for k in range(self.count):
      pos = list(self.centre[k] + self.across[k] * self.offset[k]) + [self.height / 2]
      body = spec.worldbody.add_body(name=f'obstacle{k}', pos=pos, mocap=True)
      rgba = [0.95, 0.45, 0.1, 1.0] if self.moving[k] else [0.45, 0.45, 0.5, 1.0]
      body.add_geom(name=f'obstacle{k}', type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[self.half, self.half, self.height / 2], rgba=rgba,
                    contype=0, conaffinity=0)

  def offsets(self, t, speed, phase) -> tuple[jax.Array, jax.Array]:
    """Offsets along `across` (K,) at time `t` (s) and their rates (K,) m/s. jnp."""
    amp = jnp.asarray(self.amplitude, jnp.float32)
    safe = jnp.where(amp > 0, amp, 1.0)
    s = phase + speed * jnp.asarray(t, jnp.float32) / (4 * safe)
    frac = s - jnp.floor(s)
    tri = 1.0 - 4.0 * jnp.abs(frac - 0.5)
    rate = jnp.where(frac < 0.5, speed, -speed) * (amp > 0)
    return jnp.asarray(self.offset, jnp.float32) + amp * tri, rate

  def positions(self, t, speed, phase) -> jax.Array:
    """Obstacle centres float32 (K, 3) at time `t` (s) for speeds/phases (K,). jnp."""
    off, _ = self.offsets(t, speed, phase)
    xy = jnp.asarray(self.centre, jnp.float32) + jnp.asarray(self.across, jnp.float32) * off[:, None]
    z = jnp.full((self.count, 1), self.height / 2, jnp.float32)
    return jnp.concatenate([xy, z], -1)

  def distances(self, xy, obstacle_xy) -> jax.Array:
    """Distance (K,) from `xy` (2,) to each footprint centred at `obstacle_xy` (K, 2)."""
    q = jnp.abs(jnp.asarray(xy, jnp.float32)[None] - obstacle_xy) - self.half
    return jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1) + jnp.minimum(jnp.max(q, -1), 0.0)

  def draw(self, ax, obstacle_xy=None, lanes: bool = True):
    """Draws the obstacles from above (at `obstacle_xy` (K, 2), or their layout
    positions) and, with `lanes`, the strips the moving ones sweep."""
    import matplotlib.patches as patches
    h = self.half
    if obstacle_xy is None:
      obstacle_xy = self.centre + self.across * self.offset[:, None]
    for k in range(self.count):
      if lanes and self.moving[k]:
        ext = np.abs(self.across[k]) * (self.amplitude[k] + h) + np.abs(self.across[k][::-1]) * h
        ax.add_patch(patches.Rectangle(self.centre[k] - ext, *(2 * ext), color='#f5b041',
                                       alpha=0.25, lw=0))
      colour = '#e67e22' if self.moving[k] else '#707080'
      ax.add_patch(patches.Rectangle(np.asarray(obstacle_xy[k]) - h, 2 * h, 2 * h,
                                     color=colour, lw=0, zorder=4))


class DynamicEnv(turtlebot.TurtlebotEnv):
  """The Turtlebot env with moving and static obstacles. See the module docstring.

  Extra `info` (besides the Turtlebot's):
    obstacle_speed  float32 (K,) m/s (0 for static boxes); obstacle_phase float32 (K,)
    obstacle_xy     float32 (K, 2) obstacle centres now
    step_count      int32 () steps since the reset (time = step_count * dt)
    threat_distance float32 () distance from the LIDAR site to the nearest footprint of
                    a moving box that threatens: one whose strip the robot has not yet
                    entered (its arc length is short of the strip by more than
                    `collision_distance`) and that is in the robot's line across the
                    corridor (within half its side + `collision_distance`) or moving
                    toward it; NO_OBSTACLE if none (privileged: the hand-crafted
                    switcher's input)
    yaw             float32 () robot heading (rad), for plots
  """
  meta_info_keys = ('threat_distance',)  # the hand-crafted switcher's input

  def __init__(self, config: DynamicConfig = DynamicConfig()):
    super().__init__(config)

  @property
  def obstacles(self) -> ObstacleLayout:
    """The obstacles of the layout the env runs on (traced inside `use_layout` and
    a pool's steps; numpy outside)."""
    return self.scene

  def _placed(self) -> ObstacleLayout:
    """The obstacles for traced code, behind an optimization barrier: an env built
    for a layout then computes with them as one running the layout as data does
    (folded in as constants they round otherwise, 1e-7 m apart after a step)."""
    return jax.lax.optimization_barrier(jax.tree.map(jnp.asarray, self.scene))

  # ------------------------------------------------------------------ scene
  def _scene_layout(self, course: arena.Course) -> ObstacleLayout:
    return ObstacleLayout.build(course, self.config)

  def _build_model(self, course: arena.Course, scene: ObstacleLayout) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(turtlebot.MODEL_PATH)
    spec.modelname = f'turtlebot_{course.spec.name}_{course.seed}_dynamic'
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    course.add_to_spec(spec)
    scene.add_to_spec(spec)
    m = spec.compile()
    ids = [int(m.body_mocapid[m.body(f'obstacle{k}').id]) for k in range(scene.count)]
    assert ids == list(range(scene.count)), ids  # mocap index = obstacle index
    return m

  def _start_cells(self, course, n_start, scene: ObstacleLayout):
    # Never on an obstacle's cell (a box could stand or sweep there): the first n_start
    # cells without one, as many on every layout (obstacles are never in the last two).
    taken = set(np.asarray(scene.cell).tolist())
    return [k for k in range(course.n - 2) if k not in taken][:n_start]

  def _scene_reset(self, rng):
    n = self.scene.count
    c = self.config
    k_speed, k_phase = jax.random.split(jax.random.fold_in(rng, _OBSTACLE_STREAM))
    placed = self._placed()
    moving = jnp.asarray(placed.moving)
    speed = jnp.where(moving, jax.random.uniform(k_speed, (n,), minval=c.speed_min,
                                                 maxval=c.speed_max), 0.0)
    phase = jnp.where(moving, jax.random.uniform(k_phase, (n,)), 0.0)
    extra = {'obstacle_speed': speed.astype(jnp.float32),
             'obstacle_phase': phase.astype(jnp.float32),
             'step_count': jnp.zeros((), jnp.int32)}
    return placed.positions(0.0, speed, phase), extra

  def obstacle_positions(self, t, speed, phase) -> jax.Array:
    """Obstacle centres float32 (K, 3) at time `t` s (see the module docstring)."""
    return self._placed().positions(t, speed, phase)

  def _obstacle_info(self, data: mjx.Data, info: dict) -> dict:
    L, c = self._placed(), self.config
    obstacle_xy = data.mocap_pos[:, :2].astype(jnp.float32)
    site = data.site_xpos[self._site, :2].astype(jnp.float32)
    dist = L.distances(site, obstacle_xy)
    t = info['step_count'].astype(jnp.float32) * jnp.float32(self.dt)
    off, rate = L.offsets(t, info['obstacle_speed'], info['obstacle_phase'])
    # The robot's offset across each box's strip, and the box's relative to it.
    robot = jnp.sum((site[None] - jnp.asarray(L.centre, jnp.float32)) *
                    jnp.asarray(L.across, jnp.float32), -1)
    rel = off - robot
    in_line = jnp.abs(rel) < L.half + c.collision_distance
    closing = rel * rate < 0
    # Not yet entered: the robot is short of the strip the box sweeps (by the collision
    # distance); once in it, waiting is the worst choice, so the switcher drives on.
    s_robot = info['progress'] * self.course.length
    # In float32 whether the layout is numpy or data (the same episodes either way).
    ahead = (jnp.asarray(L.arc, jnp.float32) - jnp.float32(L.half)
             - c.collision_distance > s_robot)
    threat = jnp.asarray(L.moving) & ahead & (in_line | closing)
    nearest = jnp.min(jnp.where(threat, dist, NO_OBSTACLE), initial=NO_OBSTACLE)
    return {'obstacle_xy': obstacle_xy, 'threat_distance': nearest.astype(jnp.float32),
            'yaw': base.quat_yaw(data.qpos[3:7]).astype(jnp.float32)}

  def _min_range(self, data: mjx.Data) -> jax.Array:
    walls = super()._min_range(data)
    if not self.scene.count:
      return walls
    d = self._placed().distances(data.site_xpos[self._site, :2], data.mocap_pos[:, :2])
    return jnp.minimum(walls, jnp.min(d))

  # ------------------------------------------------------------------ brax API
  def reset(self, rng: jax.Array) -> base.State:
    state = super().reset(rng)
    info = dict(state.info)
    info.update(self._obstacle_info(state.pipeline_state, info))
    return state.replace(info=info)

  def step(self, state: base.State, action: jax.Array) -> base.State:
    steps = state.info['step_count'] + 1
    t = steps.astype(jnp.float32) * jnp.float32(self.dt)
    mocap = self._placed().positions(t, state.info['obstacle_speed'],
                                     state.info['obstacle_phase'])
    data = state.pipeline_state
    data = data.replace(mocap_pos=mocap.astype(data.mocap_pos.dtype))
    out = super().step(state.replace(pipeline_state=data), action)
    info = dict(out.info)
    info['step_count'] = steps
    # From the physics state, so after a fault it would hold NaN: zeroed like the rest.
    info.update(base.sanitize(self._obstacle_info(out.pipeline_state, info), out.info['fault'] > 0))
    return out.replace(info=info)

  def draw_scene(self, ax, info=None):
    """The obstacles from above at `info['obstacle_xy']` (or their layout positions)."""
    self.obstacles.draw(ax, None if info is None else np.asarray(info['obstacle_xy']))


class DynamicPoolEnv(turtlebot.LayoutPool, DynamicEnv):
  """The dynamic-obstacle env on a pool of layouts, each with its own obstacles
  (`turtlebot.LayoutPool`; `info['layout']`), e.g. to train across layouts."""


def make_dynamic(**overrides) -> DynamicEnv:
  """Builds a dynamic-obstacle env; keyword arguments override `DynamicConfig` fields
  (with a `layout_pool`, a `DynamicPoolEnv`)."""
  config = config_lib.build(DynamicConfig, overrides, 'turtlebot-dynamic')
  return DynamicPoolEnv(config) if config.layout_pool else DynamicEnv(config)
