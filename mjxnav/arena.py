"""Procedural maze-like courses for the wheeled robot.

A course is a self-avoiding walk of square cells on a grid: a corridor of straight runs
and right-angle turns between walls. Each run of cells belongs to a *block* with a visual
theme, and the theme index is the cell's region label:

  region 0, "brick":  textured brick walls on a plain light floor   (elementary env 1)
  region 1, "dark":   black walls on a purple floor                  (elementary env 2)

Layouts differ too: "straights" has long runs (3-6 cells) between turns; "winding" turns
after every 1-2 cells. Walls sit on the cell edges the path does not cross; collinear
edges of one theme merge into one box, so a course of ~40 cells has ~40-70 boxes.

The centreline runs through the cell centres from the start cell to the entry of the
goal (last) cell; `progress` is the arc length of the nearest point on it, divided by
its length (0 at the start cell's centre, 1 on entering the goal cell). `region_at` and
`progress` take jnp arrays and work inside jit/vmap (grid lookups, no Python loops).

Layouts of one course can share one compilation: `common_padding` gives sizes that fit
them all (grid shape, wall count), and a course built with that `pad` has its grid,
floor texture and wall list at exactly those sizes (neutral cells; tiny stand-in walls
in an outside corner cell, hidden behind the corridor's walls). Its jnp queries read
`Course.arrays`, so the arrays of another layout padded alike can replace them inside a
traced function (`mjxnav.envs.turtlebot.TurtlebotEnv.use_layout`).

Walls take no part in contact (contype = conaffinity = 0): the env ends an episode on
the LIDAR's minimum range before the body could reach one, and 60 box pairs per physics
substep would cost more than the rest of the model. The floor is one plane whose texture
has one texel per cell, coloured by the cell's theme.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from mjxnav._mjx import mujoco
from mjxnav.errors import ConfigError, unknown
from mjxnav.renderer import brick_texture

REGION_NAMES = ('brick', 'dark')

# Directions on the grid, counter-clockwise: +x, +y, -x, -y.
_DIRS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])


@dataclasses.dataclass(frozen=True)
class Theme:
  name: str
  wall_rgba: tuple[float, float, float, float]
  floor_rgb: tuple[int, int, int]  # uint8 floor colour of this theme's cells
  wall_texture: str | None  # 'brick' or None


THEMES = (
    Theme('brick', (1.0, 1.0, 1.0, 1.0), (200, 200, 190), 'brick'),
    Theme('dark', (0.04, 0.04, 0.05, 1.0), (110, 40, 150), None),
)

# One brick texture tile (8 courses of 4 bricks) spans this many metres: 5 cm courses.
BRICK_PERIOD = 0.4

# Run lengths (cells between turns) of each layout.
LAYOUTS = {'straights': (3, 6), 'winding': (1, 2), 'straight': (10_000, 10_000)}


@dataclasses.dataclass(frozen=True)
class Block:
  """A stretch of `cells` cells in one theme and layout."""
  theme: int
  layout: str
  cells: int


@dataclasses.dataclass(frozen=True)
class LayoutPadding:
  """Sizes for layouts of one course whose arrays stack: a grid of `grid_shape`
  (x, y) cells and `n_walls` wall boxes (`common_padding`)."""
  grid_shape: tuple[int, int]
  n_walls: int

  def as_tuple(self) -> tuple[int, int, int]:
    """(grid x, grid y, walls): the env option `layout_pad`."""
    return (int(self.grid_shape[0]), int(self.grid_shape[1]), int(self.n_walls))


@dataclasses.dataclass(frozen=True)
class CourseSpec:
  """What a course is made of; `build(seed)` makes one (deterministic per seed)."""
  name: str
  blocks: tuple[Block, ...]
  cell_size: float = 0.5
  wall_thickness: float = 0.04
  wall_height: float = 0.3

  def __post_init__(self):
    if not self.blocks:
      raise ConfigError(f'course {self.name!r} has no blocks')
    for b in self.blocks:
      if b.theme not in range(len(THEMES)):
        raise ConfigError(f'theme {b.theme} is not one of 0..{len(THEMES) - 1}')
      if b.layout not in LAYOUTS:
        raise unknown('layout', b.layout, LAYOUTS)
      if b.cells < 1:
        raise ConfigError(f'a block needs >= 1 cell, got {b.cells}')
    if sum(b.cells for b in self.blocks) < 3:
      raise ConfigError('a course needs at least 3 cells')
    if self.cell_size <= 2 * self.wall_thickness:
      raise ConfigError('cell_size must exceed twice the wall thickness')


COURSES = {
    'env1': CourseSpec('env1', (Block(0, 'straights', 18),)),
    'env2': CourseSpec('env2', (Block(1, 'winding', 18),)),
    'compound': CourseSpec('compound', (
        Block(0, 'straights', 10), Block(1, 'winding', 10),
        Block(0, 'straights', 10), Block(1, 'winding', 8))),
    # Training variants of env1 / env2: one layout of 48 cells holds many more local
    # turn patterns than 18 cells, so that random starts over it teach the behaviour
    # rather than one layout (docs/RESULTS.md: policies trained on env2 fail on unseen
    # layouts).
    'env1-long': CourseSpec('env1-long', (Block(0, 'straights', 48),)),
    'env2-long': CourseSpec('env2-long', (Block(1, 'winding', 48),)),
    'tiny': CourseSpec('tiny', (Block(0, 'straight', 6),)),
    'tiny-compound': CourseSpec('tiny-compound', (
        Block(0, 'straights', 4), Block(1, 'winding', 4), Block(0, 'straights', 4))),
    # Wider corridors (1 m cells) with room to dodge moving obstacles (envs/dynamic.py).
    'dynamic': CourseSpec('dynamic', (Block(0, 'straights', 16),), cell_size=1.0),
    'tiny-dynamic': CourseSpec('tiny-dynamic', (Block(0, 'straight', 5),), cell_size=1.0),
}


def one_theme(spec: CourseSpec, theme: int, name: str) -> CourseSpec:
  """`spec` with every block in `theme`: the same layouts (straights and winding),
  one look. Themes do not enter the layout's random walk, so a seed gives the same
  cells and the same walls (collinear walls of one theme merge into fewer boxes)."""
  return dataclasses.replace(spec, name=name, blocks=tuple(
      dataclasses.replace(b, theme=theme) for b in spec.blocks))


# The compound and tiny compound courses painted in one theme: an elementary policy
# trained on them meets both layouts of the compound course in its own look, so it
# can drive any layout of its theme (pi1 the brick ones, pi2 the dark ones).
for _base in ('compound', 'tiny-compound'):
  for _theme, _look in enumerate(REGION_NAMES):
    COURSES[f'{_base}-{_look}'] = one_theme(COURSES[_base], _theme, f'{_base}-{_look}')
del _base, _theme, _look


def _walk(spec: CourseSpec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
  """One attempt at a self-avoiding walk; None when it runs into itself."""
  cells = [np.array([0, 0])]
  regions = [spec.blocks[0].theme]
  heading = 0
  occupied = {(0, 0)}
  for bi, block in enumerate(spec.blocks):
    lo, hi = LAYOUTS[block.layout]
    need = block.cells - (1 if bi == 0 else 0)
    run_left = int(rng.integers(lo, hi + 1))
    last_turn = 0
    while need > 0:
      if run_left == 0:
        # Winding layouts alternate turns more often than not, so they snake.
        if block.layout == 'winding' and last_turn and rng.random() < 0.7:
          turn = -last_turn
        else:
          turn = int(rng.choice([-1, 1]))
        heading = (heading + turn) % 4
        last_turn = turn
        run_left = int(rng.integers(lo, hi + 1))
      nxt = cells[-1] + _DIRS[heading]
      # Keep corridor parts apart: the new cell may touch only the cell before it.
      touching = [tuple(nxt + d) for d in _DIRS if tuple(nxt + d) != tuple(cells[-1])]
      if tuple(nxt) in occupied or any(t in occupied for t in touching):
        return None
      cells.append(nxt)
      regions.append(block.theme)
      occupied.add(tuple(nxt))
      run_left -= 1
      need -= 1
  return np.array(cells), np.array(regions)


class Course:
  """A built course: cells, regions, walls, start and goal. Static (numpy).

  Attributes:
    spec: the CourseSpec it came from; seed: its seed.
    cells: int (n, 2) grid coordinates along the path; cell k's centre is
      `cell_size * cells[k]` in the world frame (metres).
    regions: int (n,) region label (theme index) of each cell.
    walls: float (k, 6) boxes as (cx, cy, cz, hx, hy, hz), axis-aligned.
    wall_regions: int (k,) theme of each wall.
    model_walls: float (k', 6) the walls in the model: `walls`, then with a `pad` the
      stand-ins up to its wall count.
    start_xy: float (2,) start cell centre; start_yaw: heading along the path (rad).
    arrays: what the jnp queries read (numpy; the same keys and shapes for every
      layout of one course and pad): grid int32 (gx, gy) path index per cell (-1 off
      the path), grid_origin int32 (2,), regions int32 (n,), centres float32 (n, 2),
      walls float32 (k', 6).
  """

  def __init__(self, spec: CourseSpec, seed: int = 0,
               pad: LayoutPadding | tuple[int, int, int] | None = None):
    self.spec = spec
    self.seed = int(seed)
    if pad is not None and not isinstance(pad, LayoutPadding):
      if len(pad) != 3:
        raise ConfigError(f'a layout pad is (grid x, grid y, walls), got {tuple(pad)}')
      pad = LayoutPadding((int(pad[0]), int(pad[1])), int(pad[2]))
    self.pad = pad
    rng = np.random.default_rng(self.seed)
    for _ in range(10_000):
      result = _walk(spec, rng)
      if result is not None:
        break
    else:
      raise ConfigError(f'could not lay out course {spec.name!r} without self-crossing')
    self.cells, self.regions = result
    self.n = len(self.cells)
    cs = spec.cell_size
    self.centres = self.cells.astype(np.float64) * cs
    d0 = self.cells[1] - self.cells[0]
    self.start_xy = self.centres[0].copy()
    self.start_yaw = float(np.arctan2(d0[1], d0[0]))
    # Arc length: centre k at k * cs; goal entry half a cell past centre n-2.
    self.length = (self.n - 1.5) * cs
    self._build_grid()
    self._build_walls()
    self.arrays = {
        'grid': self.grid.astype(np.int32),
        'grid_origin': np.asarray(self.grid_origin, np.int32),
        'regions': self.regions.astype(np.int32),
        'centres': self.centres.astype(np.float32),
        'walls': self.model_walls.astype(np.float32)}

  # ---------------------------------------------------------------- geometry
  def _build_grid(self):
    # A ring of neutral cells around the path; a pad grows the grid at +x and -y, so
    # the floor texture keeps each cell's texels (rows run from the +y edge, columns
    # from the -x edge) and its mip levels.
    lo = self.cells.min(0) - 1
    hi = self.cells.max(0) + 1
    if self.pad is not None:
      need = hi - lo + 1
      if self.pad.grid_shape[0] < need[0] or self.pad.grid_shape[1] < need[1]:
        raise ConfigError(f'course {self.spec.name!r} seed {self.seed} needs a grid of '
                          f'{need[0]}x{need[1]} cells; the pad has '
                          f'{self.pad.grid_shape[0]}x{self.pad.grid_shape[1]}')
      hi = np.array([lo[0] + self.pad.grid_shape[0] - 1, hi[1]])
      lo = np.array([lo[0], hi[1] - self.pad.grid_shape[1] + 1])
    self.grid_origin = lo
    grid = -np.ones(hi - lo + 1, dtype=np.int32)
    for k, c in enumerate(self.cells):
      grid[tuple(c - lo)] = k
    self.grid = grid

  def _build_walls(self):
    """Walls on every cell edge the path does not cross, merged along lines."""
    index = {tuple(c): k for k, c in enumerate(self.cells)}
    edges = {}  # (orientation, line, pos) -> theme ; orientation 0: wall along x
    for k, c in enumerate(self.cells):
      for d in _DIRS:
        nb = tuple(c + d)
        j = index.get(nb)
        if j is not None and abs(j - k) == 1:
          continue  # open: the path goes through this edge
        if d[0] != 0:  # edge on the line x = c.x + d.x/2, spanning y = c.y
          key = (1, 2 * c[0] + d[0], c[1])
        else:  # edge on the line y = c.y + d.y/2, spanning x = c.x
          key = (0, 2 * c[1] + d[1], c[0])
        edges.setdefault(key, int(self.regions[k]))
    cs, t, h = self.spec.cell_size, self.spec.wall_thickness, self.spec.wall_height
    walls, themes = [], []
    by_line = {}
    for (orient, line, pos), theme in edges.items():
      by_line.setdefault((orient, line, theme), []).append(pos)
    for (orient, line, theme), positions in sorted(by_line.items()):
      positions = sorted(positions)
      runs = [[positions[0], positions[0]]]
      for p in positions[1:]:
        if p == runs[-1][1] + 1:
          runs[-1][1] = p
        else:
          runs.append([p, p])
      for a, b in runs:
        along = (a + b) / 2 * cs
        half_len = (b - a + 1) * cs / 2 + t / 2  # overlap at corners: no gaps
        across = line / 2 * cs
        if orient == 0:
          walls.append((along, across, h / 2, half_len, t / 2, h / 2))
        else:
          walls.append((across, along, h / 2, t / 2, half_len, h / 2))
        themes.append(theme)
    self.walls = np.array(walls, dtype=np.float64)
    self.wall_regions = np.array(themes, dtype=np.int32)
    self.model_walls = self.walls
    if self.pad is not None:
      extra = self.pad.n_walls - len(self.walls)
      if extra < 0:
        raise ConfigError(f'course {self.spec.name!r} seed {self.seed} has '
                          f'{len(self.walls)} walls; the pad has room for {self.pad.n_walls}')
      # Stand-ins as tall as the walls (one height class for the renderer), in the
      # grid's corner cell: off the path, so behind the corridor's walls from inside
      # (out of every view and LIDAR scan) and farther than they are.
      corner = self.grid_origin * cs
      stand_in = (corner[0], corner[1], h / 2, t / 2, t / 2, h / 2)
      self.model_walls = np.concatenate([self.walls, np.array([stand_in] * extra).reshape(-1, 6)])

  # ---------------------------------------------------------------- queries
  def cell_index(self, xy):
    """Path index of the cell containing `xy` (float (..., 2)); -1 outside. jnp."""
    xy = jnp.asarray(xy)
    grid = jnp.asarray(self.arrays['grid'])
    ij = (jnp.floor(xy / self.spec.cell_size + 0.5).astype(jnp.int32)
          - jnp.asarray(self.arrays['grid_origin']))
    shape = jnp.asarray(grid.shape)
    inside = jnp.all((ij >= 0) & (ij < shape), axis=-1)
    ij = jnp.clip(ij, 0, shape - 1)
    k = grid[ij[..., 0], ij[..., 1]]
    return jnp.where(inside, k, -1)

  def region_at(self, xy):
    """Region label (int32) at `xy` (float (..., 2)); -1 outside the course. jnp."""
    k = self.cell_index(xy)
    return jnp.where(k >= 0, jnp.asarray(self.arrays['regions'])[jnp.maximum(k, 0)], -1)

  def region_ahead(self, progress, distance):
    """Region label (int32) of the centreline point `distance` m further along the
    path than `progress` (the fraction of `length`, as `progress(xy)` gives). jnp."""
    s = jnp.asarray(progress, jnp.float32) * self.length + distance
    return self.region_at(self.centreline_point(s))

  def progress(self, xy):
    """Progress along the centreline in [0, 1] at `xy` (float (..., 2)). jnp.

    Nearest point on the two centreline segments touching the cell that holds `xy`;
    1 inside the goal cell; 0 outside the course.
    """
    xy = jnp.asarray(xy, jnp.float32)
    k = self.cell_index(xy)
    kk = jnp.clip(k, 0, self.n - 1)
    centres = jnp.asarray(self.arrays['centres'])
    cs = self.spec.cell_size

    def project(a_idx, b_idx):
      a, b = centres[a_idx], centres[b_idx]
      ab = b - a
      t = jnp.clip(jnp.sum((xy - a) * ab, -1) / (cs * cs), 0.0, 1.0)
      p = a + t[..., None] * ab
      return jnp.sum((xy - p) ** 2, -1), (a_idx + t) * cs

    d_in, s_in = project(jnp.maximum(kk - 1, 0), jnp.maximum(kk, 1))
    d_out, s_out = project(jnp.minimum(kk, self.n - 2), jnp.minimum(kk + 1, self.n - 1))
    s = jnp.where(d_in < d_out, s_in, s_out)
    prog = jnp.clip(s / self.length, 0.0, 1.0)
    prog = jnp.where(kk == self.n - 1, 1.0, prog)
    return jnp.where(k >= 0, prog, 0.0)

  def region_spans(self) -> list[tuple[float, float, int]]:
    """The course's blocks along the centreline: (start, end, region) in metres of
    arc length (as `progress(xy) * length`). A block starts where the path enters its
    first cell (half a cell before that cell's centre; the start cell's block at 0)
    and the last ends at `length`, the goal cell's entry."""
    cs = self.spec.cell_size
    starts = [0] + [k for k in range(1, self.n) if self.regions[k] != self.regions[k - 1]]
    edges = [0.0] + [(k - 0.5) * cs for k in starts[1:]] + [self.length]
    return [(edges[i], edges[i + 1], int(self.regions[k])) for i, k in enumerate(starts)]

  def centreline_point(self, s):
    """The centreline point (float32 (..., 2)) at arc length `s` metres (clipped). jnp."""
    cs = self.spec.cell_size
    s = jnp.clip(jnp.asarray(s, jnp.float32), 0.0, (self.n - 1) * cs)
    i = jnp.clip(jnp.floor(s / cs).astype(jnp.int32), 0, self.n - 2)
    frac = (s - i * cs) / cs
    centres = jnp.asarray(self.arrays['centres'])
    return centres[i] + frac[..., None] * (centres[i + 1] - centres[i])

  def wall_distance(self, xy):
    """Distance (metres) from `xy` (float (2,)) to the nearest wall footprint. jnp.

    This is the minimum range of an ideal planar LIDAR at `xy` below the wall tops.
    """
    w = jnp.asarray(self.arrays['walls'])
    q = jnp.abs(jnp.asarray(xy, jnp.float32)[None, :] - w[:, :2]) - w[:, 3:5]
    outside = jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1)
    inside = jnp.minimum(jnp.max(q, -1), 0.0)
    return jnp.min(outside + inside)

  def start_pose(self, cell: int = 0) -> tuple[np.ndarray, float]:
    """Centre and heading (along the path) of cell `cell` (for random starts)."""
    cell = int(np.clip(cell, 0, self.n - 2))
    d = self.cells[cell + 1] - self.cells[cell]
    return self.centres[cell].copy(), float(np.arctan2(d[1], d[0]))

  @property
  def switches(self) -> int:
    """Number of theme changes along the path."""
    return int(np.sum(self.regions[1:] != self.regions[:-1]))

  # ---------------------------------------------------------------- MJCF
  def add_to_spec(self, spec: mujoco.MjSpec, brick: np.ndarray | None = None,
                  floor_texels_per_cell: int = 8):
    """Adds floor, walls, materials and lights of this course to an `MjSpec`.

    Brick walls use non-uniform texture mapping with `texrepeat` = face size / brick
    period, one material per wall length, so MuJoCo's renderer and ours show the same
    0.4 m brick period (MuJoCo stretches `texuniform` textures on long box faces).
    """
    cs = self.spec.cell_size
    # Floor texture: `floor_texels_per_cell` texels per grid cell, the cell's theme
    # colour (neutral outside); several texels per cell keep edges crisp when filtered.
    gx, gy = self.grid.shape
    k = int(floor_texels_per_cell)
    cells = np.full((gy, gx, 3), 150, dtype=np.uint8)
    for idx, c in enumerate(self.cells):
      i, j = c - self.grid_origin
      # Texture rows run from the far (+y) edge down; columns along +x.
      cells[gy - 1 - j, i] = THEMES[int(self.regions[idx])].floor_rgb
    floor = np.repeat(np.repeat(cells, k, axis=0), k, axis=1)
    size_x, size_y = gx * cs / 2, gy * cs / 2
    centre = (self.grid_origin + (np.array([gx, gy]) - 1) / 2) * cs
    t_floor = spec.add_texture(name='course_floor', type=mujoco.mjtTexture.mjTEXTURE_2D,
                               width=gx * k, height=gy * k, nchannel=3)
    t_floor.data = floor.tobytes()
    spec.add_material(name='course_floor', textures=['', 'course_floor'],
                      texrepeat=[1, 1], texuniform=False, specular=0.0, shininess=0.0)
    spec.worldbody.add_geom(name='floor', type=mujoco.mjtGeom.mjGEOM_PLANE,
                            size=[size_x, size_y, 0.05], pos=[centre[0], centre[1], 0],
                            material='course_floor', contype=0, conaffinity=1,
                            condim=3, friction=[1.0, 0.005, 0.0001])
    # A sky, so that black walls stand out against it (the renderer's background is
    # the skybox's mean colour).
    spec.add_texture(name='sky', type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64,
                     rgb1=[0.62, 0.72, 0.86], rgb2=[0.62, 0.72, 0.86])
    brick = brick_texture(128, 128) if brick is None else brick
    t_brick = spec.add_texture(name='brick', type=mujoco.mjtTexture.mjTEXTURE_2D,
                               width=brick.shape[1], height=brick.shape[0], nchannel=3)
    t_brick.data = np.ascontiguousarray(brick).tobytes()
    spec.add_material(name='wall_dark', rgba=list(THEMES[1].wall_rgba), specular=0.0)
    brick_materials = {}
    themes = np.concatenate([self.wall_regions,
                             np.ones(len(self.model_walls) - len(self.walls), np.int32)])
    for i, (w, r) in enumerate(zip(self.model_walls, themes)):
      if r == 0:
        length = 2 * max(w[3], w[4])
        name = f'wall_brick_{length:.3f}'
        if name not in brick_materials:
          spec.add_material(name=name, textures=['', 'brick'], texuniform=False,
                            texrepeat=[length / BRICK_PERIOD, 2 * w[5] / BRICK_PERIOD],
                            rgba=list(THEMES[0].wall_rgba), specular=0.0)
          brick_materials[name] = True
        material = name
      else:
        material = 'wall_dark'
      spec.worldbody.add_geom(name=f'wall{i}', type=mujoco.mjtGeom.mjGEOM_BOX,
                              pos=w[:3], size=w[3:], material=material,
                              contype=0, conaffinity=0)
    spec.worldbody.add_light(name='sun', type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             pos=[0, 0, 5], dir=[0.3, 0.2, -1.0], diffuse=[0.6, 0.6, 0.6],
                             ambient=[0.2, 0.2, 0.2], castshadow=False)

  # ---------------------------------------------------------------- plotting
  def draw(self, ax, show_regions: bool = True, show_centreline: bool = True):
    """Draws the course from above on a matplotlib axis (metres)."""
    import matplotlib.patches as patches
    cs = self.spec.cell_size
    colours = [np.array(t.floor_rgb) / 255 for t in THEMES]
    if show_regions:
      for c, r in zip(self.centres, self.regions):
        ax.add_patch(patches.Rectangle(c - cs / 2, cs, cs, color=colours[r], lw=0))
    for w, r in zip(self.walls, self.wall_regions):
      ax.add_patch(patches.Rectangle(w[:2] - w[3:5], 2 * w[3], 2 * w[4],
                                     color=('#9c4a2f' if r == 0 else '#111111'), lw=0))
    if show_centreline:
      ax.plot(self.centres[:, 0], self.centres[:, 1], ':', color='0.4', lw=1)
    goal = self.centres[-1]
    ax.add_patch(patches.Rectangle(goal - cs / 2, cs, cs, fill=False, ec='gold', lw=2,
                                   hatch='//'))
    ax.plot(*self.start_xy, 'o', color='limegreen', ms=8, mec='k')
    ax.arrow(*self.start_xy, 0.25 * np.cos(self.start_yaw), 0.25 * np.sin(self.start_yaw),
             width=0.02, color='limegreen')
    ax.set_aspect('equal')
    lo = self.walls[:, :2].min(0) - 0.3
    hi = self.walls[:, :2].max(0) + 0.3
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')


def make_course(name: str, seed: int = 0,
                pad: LayoutPadding | tuple[int, int, int] | None = None) -> Course:
  """Builds the named course (see `COURSES`) with a layout seed (and a `pad`)."""
  if name not in COURSES:
    raise unknown('course', name, COURSES)
  return Course(COURSES[name], seed, pad)


# `standard_padding` fits the layouts of these seeds (and, its margins tell, most others).
STANDARD_PAD_SEEDS = range(256)


@functools.cache
def standard_padding(name: str) -> LayoutPadding:
  """The pad that layouts of course `name` share by default (`padding_for`): the
  smallest that fits seeds `STANDARD_PAD_SEEDS` (compound: a 27x26 grid, 44 walls,
  against 35 walls on average). Fixed per course, so that a layout's episodes do not
  depend on the other layouts evaluated beside it."""
  return common_padding(name, STANDARD_PAD_SEEDS)


def padding_for(name: str, seed: int) -> LayoutPadding:
  """`standard_padding(name)`, grown where layout `seed` needs more (such a layout
  compiles apart from the standard ones)."""
  std, own = standard_padding(name), common_padding(name, [seed])
  return LayoutPadding((max(std.grid_shape[0], own.grid_shape[0]),
                        max(std.grid_shape[1], own.grid_shape[1])),
                       max(std.n_walls, own.n_walls))


def common_padding(name: str, seeds: Sequence[int]) -> LayoutPadding:
  """The smallest pad that fits every layout `seeds` of course `name`."""
  courses = [make_course(name, s) for s in seeds]
  if not courses:
    raise ConfigError('common_padding needs at least one course seed')
  shape = np.max([c.grid.shape for c in courses], axis=0)
  return LayoutPadding((int(shape[0]), int(shape[1])), max(len(c.walls) for c in courses))


def course_names() -> Sequence[str]:
  return tuple(COURSES)
