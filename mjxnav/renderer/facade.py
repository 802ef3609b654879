"""`Renderer`: the camera and LIDAR of one model, built once, rendering pure functions.

The class holds configuration and the scene tables; its methods hand the work to the
package's modules (`camera`, `lidar`, `pallas`).
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.struct
import jax

from mjxnav._mjx import mujoco, mjx
from mjxnav.errors import ConfigError, unknown
from mjxnav.renderer import camera as camera_lib
from mjxnav.renderer import columns, lidar as lidar_lib, pallas, shade
from mjxnav.renderer import scene as scene_lib

METHODS = ('auto', 'dense', 'columns')
SHADINGS = ('xla', 'pallas', 'auto')
TEXTURE_FILTERS = ('nearest', 'bilinear', 'mipmap')

_static = lambda default: flax.struct.field(pytree_node=False, default=default)


@flax.struct.dataclass
class Renderer:
  """A raycast camera (RGB, depth, geom ids) and planar LIDAR for one MuJoCo model.

  Build with `Renderer.build`. The scene's tables (geoms, textures, height fields,
  meshes) are pytree leaves; everything else is static configuration, so a Renderer
  can be closed over or passed to `jax.jit` (recompiling only when the static
  configuration changes).
  """
  scene: scene_lib.Scene
  # --- camera and method
  width: int = _static(64)
  height: int = _static(48)
  method: str = _static('dense')
  camera_id: int = _static(0)
  tan_half_fovy: float = _static(0.414)
  col_vis: tuple = _static(())         # visible geom indices of the columns method's walls
  col_classes: tuple = _static(())     # how columns pick candidates (`columns.height_classes`)
  # --- shading
  lights: tuple = _static(())          # scene.Light per active model light
  headlight: scene_lib.Headlight | None = _static(None)
  global_ambient: float = _static(0.0)
  fog: tuple | None = _static(None)    # (start, end) metres
  background: tuple = _static((0.0, 0.0, 0.0))
  texture_filter: str = _static('mipmap')
  has_textures: bool = _static(False)
  shading: str = _static('xla')

  @classmethod
  def build(cls, mj_model: mujoco.MjModel, camera: str | int, width: int, height: int,
            *, method: str = 'auto', exclude_bodies: Sequence[str | int] = (),
            headlight: bool = True, fog: tuple[float, float] | None = None,
            background: tuple[float, float, float] | None = None,
            geom_groups: Sequence[int] = (0, 1, 2), texture_filter: str = 'mipmap',
            max_layers: int = 4, max_mesh_faces: int = 4096,
            shading: str = 'auto') -> 'Renderer':
    """Analyses `mj_model` once and returns a Renderer for camera `camera`.

    Args:
      mj_model: the compiled model (the same one the mjx.Model came from).
      camera: camera name or id; MuJoCo's convention: looks along its -z, y up,
        `fovy` vertical, pixel (0, 0) top-left.
      width, height: image size in pixels.
      method: 'dense', 'columns' or 'auto' (columns when the scene has wall boxes and
        the camera is level in the model's reference pose, else dense).
      exclude_bodies: bodies (names or ids) whose subtrees are invisible, e.g. the
        robot carrying the camera.
      headlight: light from the camera as MuJoCo's headlight (`m.vis.headlight`; off
        where the model sets `active="0"`). False: no headlight.
      fog: (start, end) in metres: linear blend towards the background colour.
      background: RGB in [0, 1] where no geom is hit; default: the mean colour of the
        model's skybox texture, black if it has none (as `mujoco.Renderer`).
      geom_groups: geom groups that are visible; default that of `mujoco.Renderer`.
      texture_filter: 'nearest', 'bilinear' or 'mipmap' (bilinear on the mip level
        matching each pixel's footprint; anti-aliased).
      max_layers: most candidate walls per image column in the columns method.
      max_mesh_faces: limit on the mesh triangles cast by brute force.
      shading: how RGB frames are shaded: 'xla' (jax.numpy), 'pallas' (one fused
        kernel, `mjxnav.renderer.pallas`: Triton on the GPU, interpreted elsewhere;
        for the columns method with one wall layer, planes and directional lights) or
        'auto', the default ('pallas' where the scene allows it and the default
        backend is a GPU: the same frames, 1.9-2.6x as fast at 8-32k envs on an
        H200, docs/PERFORMANCE.md). Depth, segmentation and LIDAR are the same
        either way.

    Raises:
      ConfigError: bad arguments, or no geom visible. UnknownNameError: unknown camera
        or body names.
      ModelError: a camera that is not a perspective camera given by fovy.
    """
    m = mj_model
    width, height, fog, background, groups = _check_options(
        width, height, method, texture_filter, fog, background, geom_groups, max_layers,
        shading)
    cam, tan_half = scene_lib.camera(m, camera)
    excluded = scene_lib.excluded_bodies(m, exclude_bodies)
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)
    vis = scene_lib.visible_geoms(m, excluded, groups, max_mesh_faces)
    method, col_vis, col_classes = columns.configure(m, d0, vis, cam, method, max_layers)
    scene, has_textures = scene_lib.build_scene(m, vis)
    lights = scene_lib.lights(m)
    hl = scene_lib.headlight(m, headlight)
    r = cls(scene=scene, width=width, height=height, method=method, camera_id=cam,
            tan_half_fovy=tan_half, col_vis=col_vis, col_classes=col_classes,
            lights=lights, headlight=hl,
            global_ambient=0.3 if (not lights and hl is None) else 0.0, fog=fog,
            background=scene_lib.background(m) if background is None else background,
            texture_filter=texture_filter, has_textures=has_textures)
    return r.with_shading(shading)

  def with_shading(self, shading: str) -> 'Renderer':
    """This renderer with another `shading` ('xla', 'pallas' or 'auto', see `build`).

    Raises ConfigError for 'pallas' where the scene is outside the fused kernel's scope.
    """
    if shading not in SHADINGS:
      raise unknown('shading', shading, SHADINGS)
    why = pallas.unsupported(self)
    if shading == 'auto':
      shading = 'pallas' if why is None and jax.default_backend() == 'gpu' else 'xla'
    if shading == 'pallas' and why is not None:
      raise ConfigError(f"renderer: shading='pallas' is not available for this scene: {why}")
    return self.replace(shading=shading)

  @property
  def other_vis(self) -> tuple[int, ...]:
    """Visible geoms (rows of `scene.geoms`) that the columns method casts densely."""
    col = set(self.col_vis)
    return tuple(i for i in range(len(self.scene.geoms.types)) if i not in col)

  # ------------------------------------------------------------------- camera
  def rays(self, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
    """The camera rays this renderer casts for `data`.

    Returns:
      origin: float32 (3,), the camera position (world frame).
      directions: float32 (H, W, 3), unit, world frame; row 0 is the top of the image.
        For method 'columns' these are the levelled camera's rays (same position and
        yaw, no pitch or roll), which is what that method renders.
    """
    return camera_lib.rays(self, data)

  def render(self, data: mjx.Data, segmentation: bool = False):
    """Renders the camera's view of one `mjx.Data` (vmap for a batch).

    Args:
      data: the state (needs geom_xpos/xmat, cam_xpos/xmat, xpos/xmat: kinematics).
      segmentation: also return the geom id of each pixel.

    Returns:
      rgb: uint8 (H, W, 3), row 0 at the top.
      depth: float32 (H, W), distance along each pixel's unit ray (metres), inf where
        nothing is hit.
      geom_id (only if segmentation): int32 (H, W), model geom id, -1 where none.
    """
    if self.shading == 'pallas' and not segmentation:
      return pallas.render(self, data)
    return camera_lib.render(self, data, segmentation)

  def depth(self, data: mjx.Data) -> jax.Array:
    """Depth only (float32 (H, W), inf where nothing is hit), skipping all shading."""
    return camera_lib.depth(self, data)

  # -------------------------------------------------------------------- lidar
  def lidar_geoms(self, site: str | int) -> tuple[int, ...]:
    """Model geom ids a LIDAR at `site` sees: visible geoms off the site's robot."""
    return lidar_lib.seen_geoms(self.scene, site)

  def lidar(self, data: mjx.Data, site: str | int, n_rays: int = 360,
            max_range: float = 3.5, fov: float = 2 * math.pi,
            min_range: float = 0.0) -> jax.Array:
    """A planar range scan from `site` (vmap for a batch).

    Rays lie in the site's xy-plane at `lidar_angles(n_rays, fov)` (a full circle starts
    along the site's +x, counter-clockwise). The robot does not see itself: geoms in
    the subtree of the site's root body are skipped (as are invisible geoms, see
    `Renderer.build`).

    Returns:
      float32 (n_rays,): range in metres, clipped to [min_range, max_range];
      max_range where nothing is hit within it.
    """
    return lidar_lib.scan(self.scene, data, site, n_rays, max_range, fov, min_range)

  # ---------------------------------------------------------------- reporting
  def describe(self) -> str:
    """One paragraph: method, geoms by type, wall boxes, layers, ray tests per frame."""
    return camera_lib.describe(self)

  def tests_per_frame(self) -> int:
    """Ray-primitive tests per frame (height-field cells and mesh triangles counted)."""
    return camera_lib.tests_per_frame(self)

  # ---------------------------------------- internals that tests and profiling call
  def _texture(self, s, t, tex, lod):
    """`shade.sample_texture` with this renderer's textures and filter."""
    return shade.sample_texture(self.scene.textures, self.texture_filter, s, t, tex, lod)

  def _fused_inputs(self, data):
    """`pallas.fused_inputs` (experiments/render_profile.py times the kernel on them)."""
    return pallas.fused_inputs(self, data)


def _check_options(width, height, method, texture_filter, fog, background, geom_groups,
                   max_layers, shading):
  """`Renderer.build`'s options checked: (width, height, fog, background, groups)."""
  width, height = int(width), int(height)
  if width < 1 or height < 1:
    raise ConfigError(f'renderer: width and height must be >= 1, got {width}x{height}')
  if method not in METHODS:
    raise unknown('render method', method, METHODS)
  if texture_filter not in TEXTURE_FILTERS:
    raise unknown('texture filter', texture_filter, TEXTURE_FILTERS)
  if fog is not None:
    fog = tuple(float(f) for f in fog)
    if len(fog) != 2 or not 0 <= fog[0] < fog[1]:
      raise ConfigError(f'renderer: fog must be (start, end) metres with 0 <= start < '
                        f'end, got {fog}')
  if background is not None:
    background = tuple(float(c) for c in background)
    if len(background) != 3 or not all(0 <= c <= 1 for c in background):
      raise ConfigError(f'renderer: background must be 3 floats in [0, 1] (RGB), got '
                        f'{background}')
  groups = set(int(g) for g in geom_groups)
  if not groups <= set(range(mujoco.mjNGROUP)):
    raise ConfigError(f'renderer: geom_groups must be in 0..{mujoco.mjNGROUP - 1}, got '
                      f'{sorted(groups)}')
  if max_layers < 1:
    raise ConfigError(f'renderer: max_layers must be >= 1, got {max_layers}')
  if shading not in SHADINGS:
    raise unknown('shading', shading, SHADINGS)
  return width, height, fog, background, groups
