"""Tests of mjxnav.renderer against independent oracles.

Depth against C MuJoCo's `mj_ray` cast along `Renderer.rays()`, geom ids and the camera
convention against `mujoco.Renderer` (OpenGL via OSMesa; marked `gl`), height fields
against a dense numpy raymarch, LIDAR against `mj_ray` from the site, colours against
hand-computed Lambert values and the texture's known brick period.

Scenes are small and every renderer is built and compiled once per session.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxnav._mjx import mujoco, mjx
from mjxnav.errors import ConfigError, UnknownNameError
from mjxnav.renderer import Renderer, brick_texture, lidar_angles

DEPTH_TOL = 1e-4        # metres, float32 renderer vs float64 mj_ray
WALLS_SEED = 6
GROUPS = np.array([1, 1, 1, 0, 0, 0], np.uint8)   # mujoco.Renderer's default


# ----------------------------------------------------------------------- helpers
def look_at(pos, target, roll_deg=0.0):
  """MJCF xyaxes of a camera at pos looking at target (image up ~ world z)."""
  f = np.asarray(target, float) - np.asarray(pos, float)
  f /= np.linalg.norm(f)
  x = np.cross(f, [0, 0, 1.0])
  x /= np.linalg.norm(x)
  y = np.cross(x, f)
  r = math.radians(roll_deg)
  x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
  return ' '.join(f'{v:.9f}' for v in np.concatenate([x, y]))


def make(xml):
  m = mujoco.MjModel.from_xml_string(xml)
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  return m, d, mjx.put_data(m, d)


def mj_ray_image(m, d, origin, dirs, bodyexclude=-1, geomgroup=GROUPS):
  """Distance (inf for a miss) and geom id of mj_ray along each direction (..., 3)."""
  origin = np.asarray(origin, np.float64)
  flat = np.asarray(dirs, np.float64).reshape(-1, 3)
  dist = np.empty(len(flat))
  ids = np.empty(len(flat), np.int64)
  gid = np.zeros(1, np.int32)
  for i, v in enumerate(flat):
    t = mujoco.mj_ray(m, d, origin, v, geomgroup, 1, bodyexclude, gid)
    dist[i] = np.inf if t < 0 else t
    ids[i] = gid[0]
  shape = np.asarray(dirs).shape[:-1]
  return dist.reshape(shape), ids.reshape(shape)


def assert_depth_matches(depth, ref, max_edge_pixels=2):
  """Misses agree (bar a few silhouette pixels where float32 rounding decides a graze)
  and hits agree within DEPTH_TOL."""
  depth = np.asarray(depth, np.float64)
  miss_mismatch = np.isfinite(depth) != np.isfinite(ref)
  assert miss_mismatch.sum() <= max_edge_pixels, f'{miss_mismatch.sum()} hit/miss mismatches'
  both = np.isfinite(depth) & np.isfinite(ref)
  err = np.abs(depth[both] - ref[both])
  # A silhouette pixel may hit a different (further) surface in float32; allow as many.
  bad = err > DEPTH_TOL
  assert bad.sum() <= max_edge_pixels, (
      f'{bad.sum()} pixels off by > {DEPTH_TOL} m (max {err.max():.2e})')
  assert np.median(err) < 1e-5
  return both.sum()


def render_jit(r, dx, segmentation=False):
  """r.render compiled (eager dispatch of the many small ops would be slower)."""
  return jax.jit(lambda data: r.render(data, segmentation=segmentation))(dx)


OCTAHEDRON = '0 0 1  1 0 0  0 1 0  -1 0 0  0 -1 0  0 0 -1'


def random_scene_xml(seed):
  """Every supported geom type, randomly sized, placed and rotated, plus a camera."""
  rng = np.random.default_rng(seed)
  geoms = []
  kinds = ['box', 'sphere', 'capsule', 'ellipsoid', 'cylinder'] * 2 + ['mesh']
  for i, kind in enumerate(kinds):
    x, y = rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)
    s = rng.uniform(0.1, 0.35, 3)
    euler = ' '.join(f'{a:.1f}' for a in rng.uniform(-90, 90, 3))
    rgba = ' '.join(f'{c:.2f}' for c in rng.uniform(0.2, 1, 3)) + ' 1'
    size = {'box': s, 'sphere': s[:1], 'capsule': s[:2], 'ellipsoid': s, 'cylinder': s[:2],
            'mesh': None}[kind]
    attrs = (f'type="{kind}" size="{" ".join(f"{v:.3f}" for v in size)}"'
             if size is not None else 'type="mesh" mesh="oct"')
    geoms.append(f'<geom name="g{i}" {attrs} pos="{x:.3f} {y:.3f} {rng.uniform(.3, .8):.3f}" '
                 f'euler="{euler}" rgba="{rgba}"/>')
  elev = ' '.join(f'{v:.3f}' for v in rng.uniform(0, 1, 81))
  cam_pos = [-3.2 + rng.uniform(-.3, .3), rng.uniform(-1, 1), 1.3]
  return f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
  <asset><hfield name="hf" nrow="9" ncol="9" size="1 1 .3 .1" elevation="{elev}"/>
    <mesh name="oct" vertex="{OCTAHEDRON}" scale=".25 .25 .25"/></asset>
  <worldbody><light pos="0 0 4" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="4 4 .1" rgba=".6 .6 .6 1"/>
    <geom name="terrain" type="hfield" hfield="hf" pos="2.2 .3 0" euler="0 0 25" rgba=".4 .6 .3 1"/>
    {"".join(geoms)}
    <camera name="cam" pos="{cam_pos[0]:.3f} {cam_pos[1]:.3f} {cam_pos[2]}"
            xyaxes="{look_at(cam_pos, [0.3, 0, 0.2])}" fovy="70"/>
  </worldbody></mujoco>'''


def walls_scene_xml(seed, pitch=0.0, roll=0.0):
  """Vertical wall boxes (yawed, two heights), a mocap block, a sphere, a level camera
  (optionally pitched/rolled), and a small robot carrying a LIDAR site."""
  rng = np.random.default_rng(seed)
  walls = []
  for i in range(14):
    a = rng.uniform(0, 2 * np.pi)
    r = rng.uniform(0.8, 3.0)
    h = 0.2 if i % 4 == 0 else 0.35       # two wall heights: two candidate classes
    look = 'material="tiles"' if i % 2 else 'rgba=".7 .4 .3 1"'
    walls.append(f'<geom name="w{i}" type="box" size="{rng.uniform(.2, .8):.3f} .04 {h}" '
                 f'pos="{r * np.cos(a):.3f} {r * np.sin(a):.3f} {h}" '
                 f'euler="0 0 {rng.uniform(0, 180):.1f}" {look}/>')
  yaw = rng.uniform(0, 360)
  f = np.array([math.cos(math.radians(yaw)), math.sin(math.radians(yaw)), 0.0])
  target = np.array([0, 0, 0.15]) + f + np.array([0, 0, math.tan(math.radians(pitch))])
  return f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
  <asset><texture name="tiles" type="2d" builtin="checker" rgb1=".9 .8 .7" rgb2=".5 .3 .2"
           width="32" height="32"/>
    <material name="tiles" texture="tiles" texrepeat="6 6" texuniform="true"/></asset>
  <worldbody><light pos="0 0 4" dir=".2 .1 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 .1" rgba=".5 .5 .55 1"/>
    {"".join(walls)}
    <geom name="ball" type="sphere" size=".12" pos="{1.1 * f[0]:.3f} {1.1 * f[1] + .3:.3f} .12" rgba="1 .8 0 1"/>
    <body name="block" mocap="true" pos="{0.9 * f[0] - .3 * f[1]:.3f} {0.9 * f[1] + .3 * f[0]:.3f} .25">
      <geom name="block" type="box" size=".1 .15 .25" rgba=".2 .3 .9 1"/></body>
    <body name="robot" pos="0 0 .05">
      <freejoint/>
      <geom name="base" type="box" size=".09 .07 .05" rgba=".1 .1 .1 1"/>
      <geom name="lidar_can" type="cylinder" size=".035 .02" pos="0 0 .07" rgba=".6 .1 .1 1"/>
      <site name="lidar" pos="0 0 .08"/>
      <body name="wheel" pos="0 .08 0"><joint type="hinge" axis="0 1 0"/>
        <geom name="wheel" type="sphere" size=".033" rgba="0 0 0 1"/></body>
      <camera name="cam" pos="0 0 .1" xyaxes="{look_at([0, 0, .15], target, roll)}" fovy="60"/>
    </body>
  </worldbody></mujoco>'''


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope='session')
def random_scenes():
  out = []
  for seed in (0, 1):
    m, d, dx = make(random_scene_xml(seed))
    r = Renderer.build(m, 'cam', 48, 36, method='dense')
    render = jax.jit(lambda data, r=r: r.render(data, segmentation=True))
    out.append((m, d, dx, r, render, jax.jit(r.rays)))
  return out


@pytest.fixture(scope='session')
def walls():
  m, d, dx = make(walls_scene_xml(WALLS_SEED))
  r = Renderer.build(m, 'cam', 64, 48, exclude_bodies=('robot',))
  return m, d, dx, r, jax.jit(lambda data: r.render(data, segmentation=True))


@pytest.fixture(scope='session')
def gl():
  """A factory of mujoco.Renderer (OSMesa); skips when OpenGL is unavailable."""
  try:
    probe = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8)
    probe.close()
  except Exception as e:  # noqa: BLE001 - any GL failure means "no GL here"
    pytest.skip(f'mujoco.Renderer unavailable (install libosmesa6, MUJOCO_GL=osmesa): {e}')
  made = []

  def factory(m, h, w):
    r = mujoco.Renderer(m, h, w)
    made.append(r)
    return r
  yield factory
  for r in made:
    r.close()


# --------------------------------------------------------------- depth vs mj_ray
@pytest.mark.parametrize('k', [0, 1])
def test_dense_depth_and_ids_match_mj_ray(random_scenes, k):
  m, d, dx, r, render, rays = random_scenes[k]
  assert r.method == 'dense'
  _, depth, seg = render(dx)
  origin, dirs = rays(dx)
  ref, ref_id = mj_ray_image(m, d, origin, dirs)
  hits = assert_depth_matches(depth, ref)
  seg = np.asarray(seg)
  assert hits > 0.5 * seg.size
  assert np.mean(seg == np.where(np.isfinite(ref), ref_id, -1)) > 0.995
  # Every supported type shows up in these scenes (so every intersector is tested).
  seen = {int(m.geom_type[g]) for g in np.unique(seg) if g >= 0}
  assert seen >= {0, 1, 2, 3, 4, 5, 6, 7} if k == 0 else len(seen) >= 6


def test_columns_depth_matches_mj_ray(walls):
  m, d, dx, r, render = walls
  assert r.method == 'columns'      # chosen by 'auto'
  assert len(r.col_classes) == 3    # two wall heights and the mocap block
  _, depth, seg = render(dx)
  origin, dirs = jax.jit(r.rays)(dx)
  ref, ref_id = mj_ray_image(m, d, origin, dirs, bodyexclude=m.body('robot').id)
  assert_depth_matches(depth, ref)
  assert np.mean(np.asarray(seg) == np.where(np.isfinite(ref), ref_id, -1)) > 0.995
  # Walls, the floor, the mocap block and the ball (cast densely, merged) are all seen.
  names = {m.geom(g).name for g in np.unique(seg) if g >= 0}
  assert {'floor', 'block', 'ball'} <= names and sum(n.startswith('w') for n in names) >= 2


def test_columns_equal_dense_on_a_level_camera(walls):
  m, d, dx, r, render = walls
  dense = Renderer.build(m, 'cam', 64, 48, exclude_bodies=('robot',), method='dense')
  rgb_c, depth_c, _ = render(dx)
  rgb_d, depth_d = jax.jit(dense.render)(dx)
  depth_c, depth_d = np.asarray(depth_c), np.asarray(depth_d)
  np.testing.assert_array_equal(np.isfinite(depth_c), np.isfinite(depth_d))
  fin = np.isfinite(depth_c)
  np.testing.assert_allclose(depth_c[fin], depth_d[fin], atol=DEPTH_TOL)
  # Per-column wall shading (normals, texture coordinates, lighting) equals the
  # generic per-pixel path, up to float rounding at texel and silhouette boundaries.
  diff = np.abs(np.asarray(rgb_c, int) - np.asarray(rgb_d, int)).max(-1)
  assert np.mean(diff <= 2) > 0.99 and np.mean(diff) < 0.5


def test_columns_tilted_camera_renders_levelled_rays():
  m, d, dx = make(walls_scene_xml(5, pitch=6.0, roll=4.0))
  r = Renderer.build(m, 'cam', 40, 30, method='columns', exclude_bodies=('robot',))
  origin, dirs = r.rays(dx)
  dirs = np.asarray(dirs)
  # The rays used are those of the camera levelled: no roll (rows share elevations
  # symmetric about the centre column) and no pitch (centre rays horizontal).
  assert np.allclose(np.linalg.norm(dirs, axis=-1), 1, atol=1e-6)
  assert abs(dirs[14:16, 19:21, 2].mean()) < 1e-6
  np.testing.assert_allclose(dirs[:, :, 2], dirs[:, ::-1, 2], atol=1e-6)
  cam = d.cam_xmat[0].reshape(3, 3)
  fwd = -cam[:, 2]
  hf = np.array([fwd[0], fwd[1], 0]) / np.linalg.norm(fwd[:2])
  centre = dirs[14:16, 19:21].mean((0, 1))
  assert np.dot(centre / np.linalg.norm(centre), hf) > 0.9999
  depth = jax.jit(r.depth)(dx)
  ref, _ = mj_ray_image(m, d, origin, dirs, bodyexclude=m.body('robot').id)
  assert_depth_matches(depth, ref)


def test_columns_many_poses_match_mj_ray(walls):
  """Random robot poses (one vmapped compile): every pixel's depth vs mj_ray."""
  m, d, dx, r, _ = walls
  rng = np.random.default_rng(11)
  datas, cs = [], []
  for _ in range(6):
    c = mujoco.MjData(m)
    c.qpos[:] = m.qpos0
    c.qpos[:2] = rng.uniform(-0.6, 0.6, 2)
    yaw = rng.uniform(-np.pi, np.pi)
    c.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    mujoco.mj_forward(m, c)
    cs.append(c)
    datas.append(mjx.put_data(m, c))
  batch = jax.tree.map(lambda *x: jnp.stack(x), *datas)
  depth = np.asarray(jax.jit(jax.vmap(r.depth))(batch))
  origin, dirs = jax.jit(jax.vmap(r.rays))(batch)
  for i, c in enumerate(cs):
    ref, _ = mj_ray_image(m, c, origin[i], dirs[i], bodyexclude=m.body('robot').id)
    assert_depth_matches(depth[i], ref)


def test_columns_camera_inside_a_crossing_wall():
  """From inside a wall, mj_ray reports the wall's exit or any wall entered before it."""
  xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <worldbody><geom name="floor" type="plane" size="0 0 .1"/>
      <geom name="a" type="box" size=".05 2 .3" pos="0 0 .3"/>
      <geom name="b" type="box" size="2 .05 .3" pos="0 .5 .3"/>
      <geom name="c" type="box" size="2 .05 .3" pos="0 -1.5 .3"/>
      <camera name="cam" pos=".01 0 .15" xyaxes="{look_at([.01, 0, .15], [.06, 1, .15])}" fovy="90"/>
    </worldbody></mujoco>'''
  m, d, dx = make(xml)
  r = Renderer.build(m, 'cam', 32, 24, method='columns')
  origin, dirs = r.rays(dx)
  ref, _ = mj_ray_image(m, d, origin, dirs)
  assert_depth_matches(jax.jit(r.depth)(dx), ref)


def test_columns_shade_the_exit_face_from_inside_a_wall():
  """From inside a wall the hit is the wall's exit: its face (normal, texture axes) is
  the one the ray leaves by, as the dense path (and mj_ray's box test) finds it."""
  xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <asset><texture name="t" type="2d" builtin="checker" rgb1=".9 .8 .7" rgb2=".4 .3 .2"
             width="16" height="16"/><material name="t" texture="t" texrepeat="4 4"/></asset>
    <worldbody><light pos="0 0 4" dir=".6 .3 -1" directional="true"/>
      <geom name="floor" type="plane" size="4 4 .1" rgba=".5 .5 .6 1"/>
      <geom name="wall" type="box" size="1 .05 .3" pos="0 0 .3" material="t"/>
      <camera name="cam" pos=".9 0 .15" xyaxes="{look_at([.9, 0, .15], [1.9, .1, .15])}" fovy="90"/>
    </worldbody></mujoco>'''
  m, d, dx = make(xml)
  cols = Renderer.build(m, 'cam', 32, 24, method='columns', shading='xla')
  dense = Renderer.build(m, 'cam', 32, 24, method='dense')
  rgb_c, depth_c = jax.jit(cols.render)(dx)
  rgb_d, depth_d = jax.jit(dense.render)(dx)
  depth_c = np.asarray(depth_c)
  np.testing.assert_allclose(depth_c, np.asarray(depth_d), atol=DEPTH_TOL)
  inside = depth_c < 0.5          # the pixels that see the wall's faces from inside
  assert inside.mean() > 0.3
  diff = np.abs(np.asarray(rgb_c, int) - np.asarray(rgb_d, int)).max(-1)
  assert np.mean(diff[inside] <= 2) > 0.98
  # The fused kernel (interpreted here) shades them alike.
  fused = cols.with_shading('pallas')
  np.testing.assert_array_equal(np.asarray(jax.jit(fused.render)(dx)[0]), np.asarray(rgb_c))


def test_vmap_and_jit_batch_equals_single_renders(walls):
  m, d, dx, r, render = walls
  datas = []
  for yaw in (0.0, 2.0, 4.0):
    d2 = mujoco.MjData(m)
    d2.qpos[:] = m.qpos0
    d2.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]   # turn the robot
    mujoco.mj_forward(m, d2)
    datas.append(mjx.put_data(m, d2))
  batch = jax.tree.map(lambda *x: jnp.stack(x), *datas)
  rgb_b, depth_b = jax.jit(jax.vmap(r.render))(batch)
  assert rgb_b.shape == (3, 48, 64, 3) and rgb_b.dtype == jnp.uint8
  for i, di in enumerate(datas):
    rgb, depth, _ = render(di)
    np.testing.assert_array_equal(np.asarray(rgb_b[i]), np.asarray(rgb))
    np.testing.assert_allclose(np.asarray(depth_b[i]), np.asarray(depth), rtol=1e-6)
  # The three views differ (the camera rides on the robot).
  assert not np.array_equal(np.asarray(rgb_b[0]), np.asarray(rgb_b[1]))


# ---------------------------------------------------------------- visibility
def test_invisible_geoms_groups_and_excluded_bodies():
  xml = '''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <asset><material name="clear" rgba="1 1 1 0"/></asset>
    <worldbody>
      <geom name="back" type="box" size=".1 4 4" pos="3 0 0" rgba="1 1 1 1"/>
      <geom name="alpha0" type="box" size=".1 .3 .3" pos="2 .6 0" rgba="1 0 0 0"/>
      <geom name="mat0" type="box" size=".1 .3 .3" pos="2 -.6 0" material="clear"/>
      <geom name="group4" type="sphere" size=".3" pos="2 0 .6" group="4"/>
      <body name="arm" pos="1.5 0 -.5"><geom name="arm" type="sphere" size=".2"/>
        <body name="hand" pos="0 0 .2"><geom name="hand" type="sphere" size=".1"/></body>
      </body>
      <camera name="c" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="90"/>
    </worldbody></mujoco>'''
  m, d, dx = make(xml)
  seg = np.asarray(render_jit(Renderer.build(m, 'c', 32, 24, exclude_bodies=('arm',)), dx,
                              segmentation=True)[2])
  assert set(np.unique(seg)) == {m.geom('back').id}
  seg = np.asarray(render_jit(Renderer.build(m, 'c', 32, 24, geom_groups=(0, 4)), dx,
                              segmentation=True)[2])
  assert {m.geom('group4').id, m.geom('arm').id, m.geom('hand').id} <= set(np.unique(seg))


def test_bad_arguments_raise_named_errors(walls):
  m = walls[0]
  with pytest.raises(UnknownNameError, match='camera'):
    Renderer.build(m, 'nope', 8, 8)
  with pytest.raises(UnknownNameError, match='render method'):
    Renderer.build(m, 'cam', 8, 8, method='fast')
  with pytest.raises(UnknownNameError, match='body'):
    Renderer.build(m, 'cam', 8, 8, exclude_bodies=('nobody',))
  with pytest.raises(ConfigError, match='fog'):
    Renderer.build(m, 'cam', 8, 8, fog=(3.0, 1.0))
  m2, _, _ = make('<mujoco><worldbody><geom type="sphere" size=".1"/>'
                  '<camera name="c"/></worldbody></mujoco>')
  with pytest.raises(ConfigError, match="columns"):
    Renderer.build(m2, 'c', 8, 8, method='columns')
  with pytest.raises(UnknownNameError, match='site'):
    walls[3].lidar(walls[2], 'nosite')
  # A camera that can see nothing is refused at build, not at the first frame.
  with pytest.raises(ConfigError, match='no geom is visible'):
    Renderer.build(m2, 'c', 8, 8, geom_groups=(4,))


def test_a_tracking_light_warns():
  """mjx.Data holds no light poses, so a light MuJoCo moves (track, target) is drawn
  fixed to its body: the build says so."""
  m, _, _ = make('<mujoco><worldbody><light mode="track" pos="0 0 2"/>'
                 '<geom type="sphere" size=".1"/><camera name="c"/></worldbody></mujoco>')
  with pytest.warns(UserWarning, match='track or target'):
    Renderer.build(m, 'c', 8, 8)



# ------------------------------------------------------------ fused Pallas shading
def fused_scene_xml(seed, fog=False, headlight=True, second_plane=False):
  """Walls of one height (half of them textured), a textured floor, an optional tilted
  plane, one directional light: the scope of the fused shading kernel."""
  rng = np.random.default_rng(seed)
  walls = []
  for i in range(10):
    a, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 1.6)
    look = 'material="tiles"' if i % 2 else 'rgba=".2 .25 .3 1"'
    walls.append(f'<geom name="w{i}" type="box" size="{rng.uniform(.2, .8):.3f} .04 .3" '
                 f'pos="{r * np.cos(a):.3f} {r * np.sin(a):.3f} .3" '
                 f'euler="0 0 {rng.uniform(0, 180):.1f}" {look}/>')
  plane2 = ('<geom name="ramp" type="plane" size="1 1 .1" pos="1.2 0 .4" euler="0 -60 0" '
            'material="floor"/>' if second_plane else '')
  return f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
  <visual><headlight active="{int(headlight)}"/>{'<map fogstart="1" fogend="3"/>' if fog else ''}</visual>
  <asset><texture name="tiles" type="2d" builtin="checker" rgb1=".9 .8 .7" rgb2=".5 .3 .2"
           width="32" height="32"/>
    <texture name="floor" type="2d" builtin="checker" rgb1=".6 .2 .6" rgb2=".3 .1 .3"
           width="64" height="64"/>
    <material name="tiles" texture="tiles" texrepeat="6 6" texuniform="true"/>
    <material name="floor" texture="floor" texrepeat="12 12"/></asset>
  <worldbody><light pos="0 0 4" dir=".2 .1 -1" directional="true"/>
    <geom name="floor" type="plane" size="4 4 .1" material="floor"/>
    {plane2}{"".join(walls)}
    <body name="robot" pos="0 0 .05"><freejoint/>
      <geom name="base" type="box" size=".09 .07 .05" rgba=".1 .1 .1 1"/>
      <camera name="cam" pos="0 0 .1" xyaxes="0 -1 0 0 0 1" fovy="60"/></body>
  </worldbody></mujoco>'''


def posed_batch(m, poses):
  """mjx.Data (batched) with the robot's free joint at each (x, y, yaw)."""
  frames = []
  for x, y, yaw in poses:
    d = mujoco.MjData(m)
    d.qpos[:7] = [x, y, 0.05, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    mujoco.mj_forward(m, d)
    frames.append(mjx.put_data(m, d))
  return jax.tree.map(lambda *a: jnp.stack(a), *frames)


@pytest.mark.parametrize('variant', ['mipmap', 'nearest', 'untextured', 'fog+2 planes+no headlight'])
def test_fused_shading_equals_the_xla_frames(variant):
  """The fused kernel (interpreted off the GPU) reproduces the XLA path's frames and
  depth exactly: it follows the same float32 arithmetic step by step."""
  odd = variant.startswith('fog')
  m = mujoco.MjModel.from_xml_string(fused_scene_xml(3, fog=odd, headlight=not odd,
                                                      second_plane=odd))
  h = 36 if odd else 48       # 36 rows: not a multiple of the kernel's row blocks
  kw = dict(fog=(1.0, 3.0)) if odd else {}
  xla = Renderer.build(m, 'cam', 64, h, method='columns', exclude_bodies=('robot',),
                       shading='xla', **kw)
  if variant == 'nearest':
    xla = xla.replace(texture_filter='nearest')
  if variant == 'untextured':
    xla = xla.replace(has_textures=False)
  fused = xla.with_shading('pallas')
  assert fused.shading == 'pallas' and xla.shading == 'xla'
  rng = np.random.default_rng(0)
  poses = np.c_[rng.uniform(-.4, .4, (6, 2)), rng.uniform(-np.pi, np.pi, 6)]
  batch = posed_batch(m, poses)
  rgb_x, depth_x = jax.jit(jax.vmap(xla.render))(batch)
  rgb_f, depth_f = jax.jit(jax.vmap(fused.render))(batch)
  assert rgb_f.dtype == jnp.uint8 and rgb_f.shape == rgb_x.shape == (6, h, 64, 3)
  rgb_x = np.asarray(rgb_x)
  assert len(np.unique(rgb_x.reshape(-1, 3), axis=0)) > 12       # a scene with content
  np.testing.assert_array_equal(np.asarray(rgb_f), rgb_x)
  np.testing.assert_array_equal(np.asarray(depth_f), np.asarray(depth_x))


def test_fused_shading_lowers_to_triton_for_a_gpu():
  """The kernel lowers to a Triton call for CUDA (checked here without a GPU): an op
  Triton lacks, or a block whose size is not a power of 2, fails here, not on the
  GPU."""
  m = mujoco.MjModel.from_xml_string(fused_scene_xml(3))
  fused = Renderer.build(m, 'cam', 64, 48, exclude_bodies=('robot',), shading='pallas')
  batch = posed_batch(m, [(0.0, 0.0, 0.3), (0.2, -0.1, 2.0)])
  render = jax.jit(jax.vmap(lambda d: fused.render(d)[0]))
  try:
    text = render.trace(batch).lower(lowering_platforms=('cuda',)).as_text()
  except (ImportError, NotImplementedError) as e:   # a jaxlib built without Triton
    pytest.skip(f'no Triton lowering in this jaxlib: {e}')
  assert text.count('__gpu$xla.gpu.triton') == 1


def test_fused_shading_scope_and_auto(walls):
  m = walls[0]
  # Two wall heights (two candidate layers) and a sphere: outside the kernel's scope.
  with pytest.raises(ConfigError, match='layers'):
    Renderer.build(m, 'cam', 64, 48, exclude_bodies=('robot',), shading='pallas')
  with pytest.raises(UnknownNameError, match='shading'):
    Renderer.build(m, 'cam', 64, 48, shading='triton')
  # 'auto' takes the kernel only on a GPU, and never where it does not apply.
  assert Renderer.build(m, 'cam', 64, 48, shading='auto').shading == 'xla'
  m2 = mujoco.MjModel.from_xml_string(fused_scene_xml(3))
  auto = Renderer.build(m2, 'cam', 64, 48, exclude_bodies=('robot',), shading='auto')
  assert auto.shading == ('pallas' if jax.default_backend() == 'gpu' else 'xla')
  assert Renderer.build(m2, 'cam', 64, 48, exclude_bodies=('robot',)).shading == auto.shading

# --------------------------------------------------------------- height fields
def raymarch_hfield(origin, dirs, hdata, size, pos, rot, step=2e-3, t_max=8.0):
  """First entry into MuJoCo's height-field solid by stepping + bisection (numpy).

  The solid: |x| <= sx, |y| <= sy, -base <= z <= sz * h(x, y), h interpolated on the
  cell's two triangles split along the (r, c)-(r+1, c+1) diagonal.
  """
  nr, nc = hdata.shape
  sx, sy, sz, sb = size
  o = rot.T @ (origin - pos)
  dl = dirs @ rot                      # rows: rot.T @ d

  def inside(p):
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    gx = np.clip((x + sx) / (2 * sx) * (nc - 1), 0, nc - 1 - 1e-9)
    gy = np.clip((y + sy) / (2 * sy) * (nr - 1), 0, nr - 1 - 1e-9)
    c, r = np.floor(gx).astype(int), np.floor(gy).astype(int)
    u, v = gx - c, gy - r
    h00, h10, h01, h11 = hdata[r, c], hdata[r, c + 1], hdata[r + 1, c], hdata[r + 1, c + 1]
    # barycentric interpolation on the triangle containing (u, v)
    h = np.where(u >= v, h00 + (h10 - h00) * u + (h11 - h10) * v,
                 h00 + (h11 - h01) * u + (h01 - h00) * v)
    return (np.abs(x) <= sx) & (np.abs(y) <= sy) & (z >= -sb) & (z <= sz * h)

  ts = np.arange(0, t_max, step)
  found = np.full(len(dl), np.inf)
  prev = np.zeros(len(dl))
  done = np.zeros(len(dl), bool)
  for t in ts[1:]:
    now = inside(o + t * dl) & ~done
    if now.any():
      lo, hi = prev[now], np.full(now.sum(), t)
      for _ in range(40):
        mid = (lo + hi) / 2
        ins = inside(o + mid[:, None] * dl[now])
        hi, lo = np.where(ins, mid, hi), np.where(ins, lo, mid)
      found[now] = hi
      done |= now
    prev[:] = t
  return found


def test_hfield_matches_numpy_raymarch_and_mj_ray():
  rng = np.random.default_rng(7)
  elev = ' '.join(f'{v:.3f}' for v in rng.uniform(0, 1, 12 * 12))
  xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <asset><hfield name="hf" nrow="12" ncol="12" size="1.5 1.5 .4 .15" elevation="{elev}"/></asset>
    <worldbody><light pos="0 0 3" dir="0 0 -1"/>
      <geom name="terrain" type="hfield" hfield="hf" pos=".3 .2 .1" euler="0 0 20" rgba=".4 .6 .3 1"/>
      <camera name="c" pos="-1.6 -.4 1.4" xyaxes="{look_at([-1.6, -.4, 1.4], [.4, .2, 0])}" fovy="70"/>
    </worldbody></mujoco>'''
  m, d, dx = make(xml)
  r = Renderer.build(m, 'c', 32, 24)
  origin, dirs = r.rays(dx)
  depth = np.asarray(jax.jit(r.depth)(dx))
  g = m.geom('terrain').id
  hdata = np.asarray(m.hfield_data, np.float64).reshape(12, 12)
  ref = raymarch_hfield(np.asarray(origin, np.float64), np.asarray(dirs, np.float64).reshape(-1, 3),
                        hdata, m.hfield_size[0], d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3))
  ref = ref.reshape(depth.shape)
  hits = np.isfinite(depth) & np.isfinite(ref)
  assert hits.sum() > 0.6 * depth.size
  # The march can step over a peak that a ray only grazes: allow a couple of pixels.
  assert np.all(np.isfinite(depth) == np.isfinite(ref))
  assert (np.abs(depth[hits] - ref[hits]) > 1e-4).sum() <= 2
  ref_mj, _ = mj_ray_image(m, d, origin, dirs)
  assert_depth_matches(depth, ref_mj)


# ------------------------------------------------------------------------ LIDAR
def test_lidar_matches_mj_ray_and_skips_the_robot(walls):
  m, d, dx, r, _ = walls
  ranges = np.asarray(jax.jit(lambda data: r.lidar(data, 'lidar', n_rays=90, max_range=3.5))(dx))
  assert ranges.shape == (90,) and ranges.dtype == np.float32
  # Oracle: mj_ray from the site with the robot's geoms made invisible (alpha 0).
  m2 = mujoco.MjModel.from_xml_string(walls_scene_xml(WALLS_SEED))
  robot = [g for g in range(m2.ngeom) if m2.body_rootid[m2.geom_bodyid[g]] == m2.body('robot').id]
  m2.geom_rgba[robot, 3] = 0
  d2 = mujoco.MjData(m2)
  mujoco.mj_forward(m2, d2)
  s = m.site('lidar').id
  ang = lidar_angles(90)
  assert ang[0] == 0 and np.isclose(ang[1], 2 * np.pi / 90)      # from +x, CCW
  dirs = np.stack([np.cos(ang), np.sin(ang), 0 * ang], -1) @ d2.site_xmat[s].reshape(3, 3).T
  ref, _ = mj_ray_image(m2, d2, d2.site_xpos[s], dirs)
  ref = np.minimum(ref, 3.5)
  np.testing.assert_allclose(ranges, ref, atol=DEPTH_TOL)
  # The LIDAR sits inside its own housing (radius 3.5 cm): nothing that close is seen.
  assert ranges.min() > 0.2
  # A plain mj_ray that includes the robot would see its housing at 3.5 cm.
  t_self = mujoco.mj_ray(m, d, d.site_xpos[s], dirs[0], GROUPS, 1, -1, np.zeros(1, np.int32))
  assert 0 < t_self < 0.05
  # min_range clips; partial scans are centred on +x.
  clipped = np.asarray(jax.jit(lambda data: r.lidar(data, 'lidar', n_rays=90, min_range=1.0))(dx))
  np.testing.assert_allclose(clipped, np.clip(ref, 1.0, 3.5), atol=DEPTH_TOL)
  np.testing.assert_allclose(lidar_angles(5, np.pi),
                             [-np.pi / 2, -np.pi / 4, 0, np.pi / 4, np.pi / 2], atol=1e-6)


# ----------------------------------------------------------------------- colours
def test_lambert_shading_matches_hand_computed_values():
  """A face lit nearly head-on vs one at a grazing angle: ambient + diffuse * cos."""
  a = math.radians(30)
  n1 = np.array([-math.cos(a), -math.sin(a), 0])   # the cube's -x face (right in image)
  n2 = np.array([-math.sin(a), math.cos(a), 0])    # its +y face (left in image)
  to_light = math.cos(math.radians(10)) * n1 + math.sin(math.radians(10)) * n2
  ldir = ' '.join(f'{v:.9f}' for v in -to_light)
  xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <visual><headlight active="0"/></visual>
    <worldbody>
      <light directional="true" dir="{ldir}" diffuse=".7 .7 .7" ambient=".1 .1 .1"/>
      <geom name="cube" type="box" size=".5 .5 .5" pos="2 0 0" euler="0 0 30" rgba=".8 .6 .4 1"/>
      <camera name="c" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="50"/>
    </worldbody></mujoco>'''
  m, d, dx = make(xml)
  rgb, _, seg = render_jit(Renderer.build(m, 'c', 64, 48), dx, segmentation=True)
  rgb, seg = np.asarray(rgb, float), np.asarray(seg)
  cols = np.nonzero(seg[24] == 0)[0]
  left, right = rgb[24, cols[2]], rgb[24, cols[-3]]
  base = 255 * np.array([.8, .6, .4])
  np.testing.assert_allclose(right, base * (0.1 + 0.7 * math.cos(math.radians(10))), atol=1.0)
  np.testing.assert_allclose(left, base * (0.1 + 0.7 * math.cos(math.radians(80))), atol=1.0)
  assert right.sum() > 2 * left.sum()            # the lit face is brighter than the grazing


def test_brick_wall_shows_the_brick_period(tmp_path):
  """A face-on brick wall: the mortar joints along a row repeat at the brick length."""
  tex = brick_texture(128, 128, rows=8, bricks_per_row=4, noise=0, variation=0.1)
  path = tmp_path / 'bricks.png'
  from PIL import Image
  Image.fromarray(tex).save(path)
  for uniform, rep, length in ((True, 2.5, 0.2), (False, 5.0, 0.2)):
    # texuniform: one texture period (4 bricks) per 2/texrepeat m; non-uniform:
    # texrepeat periods across the 4 m face. The camera is 0.6 m from the wall.
    xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
      <asset><texture name="b" type="2d" file="{path}"/>
        <material name="b" texture="b" texrepeat="{rep} {rep}" texuniform="{str(uniform).lower()}"/></asset>
      <worldbody><geom name="wall" type="box" size="2 .05 1" pos="0 .65 0" material="b"/>
        <camera name="c" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="60"/></worldbody></mujoco>'''
    m, d, dx = make(xml)
    w, h = 128, 48
    rgb = np.asarray(render_jit(Renderer.build(m, 'c', w, h), dx)[0], float).mean(-1)
    metres_per_px = 2 * 0.6 * math.tan(math.radians(30)) / h
    want = length / metres_per_px                       # brick length in pixels (~14)
    x = rgb - rgb.mean(axis=1, keepdims=True)
    ac = np.array([np.sum(x[:, :w - k] * x[:, k:]) for k in range(w // 2)])
    lag = 4 + int(np.argmax(ac[4:]))
    assert abs(lag - want) <= 0.1 * want, (uniform, lag, want)


def test_fog_and_background():
  xml = '''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <worldbody><geom name="near" type="box" size=".1 1 2" pos="1 1 0" rgba="1 1 1 1"/>
      <geom name="far" type="box" size=".1 1 2" pos="9 -1.5 0" rgba="1 1 1 1"/>
      <camera name="c" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="90"/></worldbody></mujoco>'''
  m, d, dx = make(xml)
  bg = (0.2, 0.4, 0.6)
  plain = Renderer.build(m, 'c', 32, 16, background=bg)
  foggy = Renderer.build(m, 'c', 32, 16, background=bg, fog=(2.0, 5.0))
  (rgb0, depth), (rgb1, _) = render_jit(plain, dx), render_jit(foggy, dx)
  rgb0, rgb1, depth = np.asarray(rgb0), np.asarray(rgb1), np.asarray(depth)
  near, far = depth < 2.0, np.isfinite(depth) & (depth > 5.0)
  assert near.any() and far.any()
  np.testing.assert_array_equal(rgb1[near], rgb0[near])
  assert np.all(np.abs(rgb1[far].astype(int) - np.round(255 * np.array(bg))) <= 1)
  assert np.all(rgb0[far].astype(int).sum(-1) > rgb1[far].astype(int).sum(-1))


def test_brick_texture_tiles_and_alternates():
  tex = brick_texture(64, 32, rows=4, bricks_per_row=2, noise=0, variation=0)
  assert tex.shape == (32, 64, 3) and tex.dtype == np.uint8
  mortar = tex[..., 0] > 180
  # Horizontal mortar rows at the top of each course; vertical joints offset by half
  # a brick on alternate courses (running bond).
  assert mortar[0].all() and mortar[8].all()
  j0 = np.nonzero(mortar[4])[0]
  j1 = np.nonzero(mortar[12])[0]
  assert set(j0) and set(j1) and not set(j0) & set(j1)
  np.testing.assert_array_equal(np.sort((j0 + 16) % 64), np.sort(j1))
  with pytest.raises(ConfigError):
    brick_texture(4, 4)


def test_packed_texel_blend_matches_float_lerp_per_channel():
  """The bilinear blend on packed texels equals a float lerp per channel (to 1 level)."""
  from mjxnav.renderer.shade import lerp_packed as _lerp_packed
  rng = np.random.default_rng(3)
  a, b = rng.integers(0, 256, (2, 500, 3))
  a[0], b[0] = 255, 255                  # the extremes, where a carry would show
  a[1], b[1] = 0, 255
  w = rng.integers(0, 257, 500)
  w[:2] = 256, 128
  pack = lambda c: (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
  out = np.asarray(_lerp_packed(jnp.asarray(pack(a), jnp.uint32),
                                jnp.asarray(pack(b), jnp.uint32), jnp.asarray(w, jnp.uint32)))
  got = np.stack([(out >> 16) & 255, (out >> 8) & 255, out & 255], -1)
  want = (a * (256 - w[:, None]) + b * w[:, None]) / 256
  assert np.all(np.abs(got - want) < 1)   # truncation: at most one level below
  np.testing.assert_array_equal(got[0], [255, 255, 255])


def test_bilinear_texture_sample_wraps_like_gl_repeat():
  """A bilinear sample (one gather of a stored 2x2 block) equals a numpy bilinear
  interpolation with GL_REPEAT wrap, edges and corners included."""
  rng = np.random.default_rng(5)
  h, w = 4, 6
  img = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
  spec = mujoco.MjSpec()
  spec.add_texture(name='t', type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h,
                   nchannel=3, data=img.reshape(-1).tolist())
  mat = spec.add_material(name='m')
  mat.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = 't'
  spec.worldbody.add_camera(name='cam', pos=[0, 0, 2])
  spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[1, 1, 0.1], material='m')
  m = spec.compile()
  r = Renderer.build(m, 'cam', 8, 6, method='dense', texture_filter='bilinear')
  s_, t_ = rng.uniform(-1.5, 2.5, (2, 400))
  s_[:4], t_[:4] = [0.0, 0.999, 0.0, 0.999], [0.0, 0.0, 0.999, 0.999]   # corners
  got = np.asarray(r._texture(jnp.asarray(s_, jnp.float32), jnp.asarray(t_, jnp.float32),
                              jnp.zeros(400, jnp.int32), jnp.zeros(400))) * 255
  x, y = (s_ % 1) * w - 0.5, (t_ % 1) * h - 0.5
  x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
  fx, fy = (x - x0)[:, None], (y - y0)[:, None]
  tx = lambda rr, cc: img[rr % h, cc % w].astype(float)
  want = ((1 - fy) * ((1 - fx) * tx(y0, x0) + fx * tx(y0, x0 + 1)) +
          fy * ((1 - fx) * tx(y0 + 1, x0) + fx * tx(y0 + 1, x0 + 1)))
  # 8-bit weights and truncation in the packed blend: within 2 levels of 255.
  assert np.abs(got - want).max() < 2.5


# ------------------------------------------------------------- OpenGL oracles
@pytest.mark.gl
@pytest.mark.parametrize('scene', ['random', 'walls'])
def test_ids_and_camera_convention_match_mujoco_renderer(gl, random_scenes, walls, scene):
  """Segmentation vs mujoco.Renderer on >= 98% of pixels, and GL's depth (along the
  optical axis) equals our ray depth times cos(ray, axis): pixel layout, fovy, aspect
  and orientation are MuJoCo's."""
  if scene == 'random':
    m, d, dx, r, render, _ = random_scenes[0]
  else:
    m, d, dx, r, render = walls
  h, w = r.height, r.width
  _, depth, seg = render(dx)
  seg, depth = np.asarray(seg), np.asarray(depth)
  m_gl = mujoco.MjModel.from_xml_string(random_scene_xml(0) if scene == 'random' else
                                        walls_scene_xml(WALLS_SEED))
  if scene == 'walls':   # hide the robot (group 5 is not drawn), as exclude_bodies does
    for gid in range(m_gl.ngeom):
      if m_gl.body_rootid[m_gl.geom_bodyid[gid]] == m_gl.body('robot').id:
        m_gl.geom_group[gid] = 5
  g = gl(m_gl, h, w)
  opt = mujoco.MjvOption()
  g.enable_segmentation_rendering()
  g.update_scene(d, 'cam', scene_option=opt)
  s = g.render()
  gl_seg = np.where(s[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), s[..., 0], -1)
  g.disable_segmentation_rendering()
  g.enable_depth_rendering()
  g.update_scene(d, 'cam', scene_option=opt)
  gl_depth = g.render()
  g.disable_depth_rendering()
  assert np.mean(seg == gl_seg) >= 0.98
  _, dirs = r.rays(dx)
  fwd = -d.cam_xmat[m.camera('cam').id].reshape(3, 3)[:, 2]
  axial = depth * (np.asarray(dirs) @ fwd)
  both = np.isfinite(axial) & (seg == gl_seg) & (gl_seg >= 0)
  rel = np.abs(axial[both] - gl_depth[both]) / gl_depth[both]
  assert np.percentile(rel, 90) < 1e-3


def test_headless_machine_gets_a_gl_backend_instead_of_an_abort(tmp_path):
  """Without MUJOCO_GL and a display, mujoco's default (GLFW) aborts the process on the
  first mujoco.Renderer; importing mjxnav first picks OSMesa or EGL where installed, or
  none, and `viz.mujoco_camera_image` then shows the scene or returns None."""
  import ctypes.util
  import json
  import os
  import subprocess
  import sys
  script = '''
import mjxnav, mujoco, os
from mjxnav import viz
m = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><camera name="c" pos="0 0 1"/>
  <geom type="sphere" size=".2" rgba="1 0 0 1"/></worldbody></mujoco>""")
im = viz.mujoco_camera_image(m, m.qpos0, "c", 8, 6)
print(os.environ["MUJOCO_GL"], "none" if im is None else im[3, 4].tolist())
'''
  env = {k: v for k, v in os.environ.items()
         if k not in ('MUJOCO_GL', 'PYOPENGL_PLATFORM', 'DISPLAY', 'WAYLAND_DISPLAY')}
  res = subprocess.run([sys.executable, '-c', script], env=env, capture_output=True,
                       text=True, timeout=120)
  assert res.returncode == 0, res.stderr[-2000:]  # GLFW's abort: -6
  backend, pixel = res.stdout.strip().splitlines()[-1].split(' ', 1)
  assert backend in ('osmesa', 'egl', 'disable')
  if backend == 'osmesa':  # the sphere straight below the camera, lit: red only
    r, g, b = json.loads(pixel)
    assert r > 60 and g < 10 and b < 10, pixel
  if not (ctypes.util.find_library('OSMesa') or ctypes.util.find_library('EGL')):
    assert backend == 'disable' and pixel == 'none'


def test_gif_video_plays_at_its_frame_rate(tmp_path):
  """Without ffmpeg (or for a .gif path) the episode video is a GIF: its frames must
  last 1/fps, which the GIF stores in milliseconds."""
  from PIL import Image
  from mjxnav import viz
  frames = [np.full((6, 8, 3), 40 * i, np.uint8) for i in range(3)]
  path = viz.write_video(str(tmp_path / 'ep.gif'), frames, fps=4)
  with Image.open(path) as im:
    durations = []
    for i in range(im.n_frames):
      im.seek(i)
      durations.append(im.info['duration'])
  assert im.n_frames == 3 and durations == [250, 250, 250]
