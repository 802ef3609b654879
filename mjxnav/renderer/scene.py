"""What a camera or LIDAR can see in one model: the scene tables, built once.

`build_scene` analyses a `mujoco.MjModel` (visible geoms, their materials and texture
mappings, textures with their mip pyramids, height fields, meshes) into a `Scene`, a
pytree of arrays plus static facts; `lights`, `headlight` and `background` read the
model's lighting. `frame_table` adds one frame's geom poses to the geom table, as the
packed rows that per-pixel code gathers (`Rows` names their columns).
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjxnav._mjx import mujoco
from mjxnav.errors import ConfigError, ModelError, unknown
from mjxnav.renderer import textures as textures_lib

# mjtGeom values of the geoms we cast against.
PLANE, HFIELD, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH = range(8)
TYPE_NAMES = ('plane', 'hfield', 'sphere', 'capsule', 'ellipsoid', 'cylinder', 'box', 'mesh')
# Texture mappings (`Rows.texmode`).
TEX_NONE, TEX_BOX, TEX_PLANAR = 0, 1, 2
# Light types (mjtLightType).
SPOT, DIRECTIONAL, POINT = 0, 1, 2
# MuJoCo's default geom rgba; a geom rgba different from it overrides the material's.
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)


# ------------------------------------------------------------------------- tables
# Columns of `Geoms.params` and of the first PARAMS columns of `frame_table` rows,
# read through `Rows`: the packed layout's one definition. Packed rather than one array
# per field: the frame table is then params plus poses, one concatenate (assembled from
# ten field arrays per frame, it compiled to ten more XLA kernels per render).
_RGBA, _EMISSION, _SIZE, _TEXREPEAT, _TEXUNIFORM, _PLANAR = 0, 4, 5, 8, 10, 11
_TYPE, _TEXTURE, _TEXMODE = 16, 17, 18
PARAMS = 20        # two spare columns (15, 19): a frame-table row is 32 floats
_POS, _MAT = PARAMS, PARAMS + 3
ROW = PARAMS + 12


class Rows:
  """Named fields of packed geom rows float32 (..., PARAMS or ROW): `Geoms.params`, or
  `frame_table` rows, which add the pose (pos, mat). Integer fields read as float32."""

  def __init__(self, a: jax.Array):
    self.a = a

  rgba = property(lambda s: s.a[..., _RGBA:_RGBA + 4])    # displayed colour
  rgb = property(lambda s: s.a[..., _RGBA:_RGBA + 3])
  emission = property(lambda s: s.a[..., _EMISSION])      # material emission
  size = property(lambda s: s.a[..., _SIZE:_SIZE + 3])    # height fields: hfield_size[:3]
  texrepeat0 = property(lambda s: s.a[..., _TEXREPEAT])   # material texrepeat
  texrepeat1 = property(lambda s: s.a[..., _TEXREPEAT + 1])
  texuniform = property(lambda s: s.a[..., _TEXUNIFORM])  # 1.0 where texuniform
  # (A0, B0, A1, B1) of the planar map s = A0 x + B0, t = A1 y + B1 (local coordinates)
  planar = property(lambda s: tuple(s.a[..., _PLANAR + i] for i in range(4)))
  type = property(lambda s: s.a[..., _TYPE])              # mjtGeom
  texture = property(lambda s: s.a[..., _TEXTURE])        # `Textures` index, -1: none
  texmode = property(lambda s: s.a[..., _TEXMODE])        # TEX_NONE, TEX_BOX, TEX_PLANAR
  pos = property(lambda s: s.a[..., _POS:_POS + 3])       # frame rows only
  mat = property(lambda s: s.a[..., _MAT:].reshape(s.a.shape[:-1] + (3, 3)))
  mat_flat = property(lambda s: s.a[..., _MAT:])          # (..., 9), row-major


def _pack(fields: dict) -> np.ndarray:
  """One geom's `Geoms.params` row (PARAMS,) float32 from its named fields."""
  row = np.zeros(PARAMS, np.float32)
  row[_RGBA:_RGBA + 4] = fields['rgba']
  row[_EMISSION] = fields['emission']
  row[_SIZE:_SIZE + 3] = fields['size']
  row[_TEXREPEAT:_TEXREPEAT + 2] = fields['texrepeat']
  row[_TEXUNIFORM] = fields['texuniform']
  row[_PLANAR:_PLANAR + 4] = fields['planar']
  row[[_TYPE, _TEXTURE, _TEXMODE]] = fields['type'], fields['texture'], fields['texmode']
  return row


@flax.struct.dataclass
class Geoms:
  """The G visible geoms, sorted by (type, model id); row i is 'visible geom i'."""
  ids: jax.Array         # int32 (G,): model geom id
  params: jax.Array      # float32 (G, PARAMS): colour, size, texture mapping, type;
                         #   read through `rows` (`Rows` names the columns)
  model_ids: tuple = flax.struct.field(pytree_node=False, default=())  # = ids
  types: tuple = flax.struct.field(pytree_node=False, default=())      # mjtGeom per row
  bodies: tuple = flax.struct.field(pytree_node=False, default=())     # model body ids

  @property
  def rows(self) -> Rows:
    """`params` read by field name."""
    return Rows(self.params)


@flax.struct.dataclass
class HField:
  """A visible height field: normalised elevations and MuJoCo's hfield_size."""
  data: jax.Array        # float32 (nrow, ncol), row 0 at local y = -size[1]
  vis: int = flax.struct.field(pytree_node=False, default=0)     # row in `Geoms`
  size: tuple = flax.struct.field(pytree_node=False, default=())  # (sx, sy, sz, base)


@flax.struct.dataclass
class Mesh:
  """A visible mesh geom's triangles, cast by brute force."""
  tri: jax.Array         # float32 (F, 3, 3): vertices per face, geom frame
  vis: int = flax.struct.field(pytree_node=False, default=0)     # row in `Geoms`


@flax.struct.dataclass
class Scene:
  """The tables of one model's visible world (pytree leaves) and its body structure."""
  geoms: Geoms
  textures: textures_lib.Textures
  hfields: tuple         # HField per visible height field, in `Geoms` order
  meshes: tuple          # Mesh per visible mesh geom, in `Geoms` order
  body_rootid: tuple = flax.struct.field(pytree_node=False, default=())
  site_names: tuple = flax.struct.field(pytree_node=False, default=())
  site_bodyid: tuple = flax.struct.field(pytree_node=False, default=())


class Light(NamedTuple):
  """One model light, posed in its body's frame (static configuration)."""
  type: int              # SPOT, DIRECTIONAL or POINT
  body: int
  pos: tuple
  dir: tuple
  ambient: tuple
  diffuse: tuple
  attenuation: tuple
  cutoff: float          # degrees
  exponent: float


class Headlight(NamedTuple):
  """MuJoCo's headlight: directional along the camera's view."""
  ambient: tuple
  diffuse: tuple


# ------------------------------------------------------------------ frame table
def frame_table(geoms: Geoms, data) -> jax.Array:
  """Per-frame geom table float32 (G, ROW): each visible geom's `Geoms.params` and its
  pose in `data` (position, rotation row-major), so that a pixel gathers its hit
  geom's material and pose as one row (read it with `Rows`)."""
  pos = data.geom_xpos[geoms.ids].astype(jnp.float32)
  mat = data.geom_xmat[geoms.ids].reshape(-1, 9).astype(jnp.float32)
  return jnp.concatenate([geoms.params, pos, mat], -1)


# ------------------------------------------------------------------ model queries
def name_or_id(m, obj, key, kind: str, count: int) -> int:
  """The id of a named (or numbered) model object; raises for unknown names."""
  if isinstance(key, (int, np.integer)):
    if not 0 <= int(key) < count:
      raise ConfigError(f'{kind} id {int(key)} out of range: the model has {count}')
    return int(key)
  i = mujoco.mj_name2id(m, obj, key)
  if i < 0:
    names = [mujoco.mj_id2name(m, obj, j) for j in range(count)]
    raise unknown(kind, key, [n for n in names if n])
  return i


def body_kind(m, b: int) -> str:
  """'static' (welded to the world), 'mocap' (welded to a mocap body) or 'moving'."""
  while b != 0:
    if m.body_mocapid[b] >= 0:
      return 'mocap'
    if m.body_jntnum[b] > 0:
      return 'moving'
    b = int(m.body_parentid[b])
  return 'static'


def excluded_bodies(m, bodies) -> set[int]:
  """Ids of the bodies in the subtrees of `bodies` (names or ids)."""
  roots = set(name_or_id(m, mujoco.mjtObj.mjOBJ_BODY, b, 'body', m.nbody) for b in bodies)
  out = set()
  for b in range(m.nbody):
    a = b
    while True:
      if a in roots:
        out.add(b)
        break
      if a == 0:
        break
      a = int(m.body_parentid[a])
  return out


def camera(m, key) -> tuple[int, float]:
  """(camera id, tan(fovy / 2)) of a perspective camera given by fovy."""
  cam = name_or_id(m, mujoco.mjtObj.mjOBJ_CAMERA, key, 'camera', m.ncam)
  if hasattr(m, 'cam_projection') and int(m.cam_projection[cam]) != 0:
    raise ModelError(f'renderer: camera {key!r} is orthographic; only perspective '
                     'cameras are supported')
  if hasattr(m, 'cam_sensorsize') and np.any(np.asarray(m.cam_sensorsize[cam]) > 0):
    raise ModelError(f'renderer: camera {key!r} is defined by sensorsize/focal; use '
                     'fovy instead')
  return cam, math.tan(math.radians(float(m.cam_fovy[cam])) / 2)


def _geom_colour(m, g: int):
  """(rgba, matid) as MuJoCo's renderer shows geom g."""
  rgba = np.array(m.geom_rgba[g], np.float64)
  mat = int(m.geom_matid[g])
  if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
    rgba = np.array(m.mat_rgba[mat], np.float64)
  return rgba, mat


def visible_geoms(m, excluded: set[int], groups: set[int], max_mesh_faces: int) -> list[int]:
  """Model ids of the geoms a camera shows, sorted by (type, id) (the dense cast
  loops over types). Raises ConfigError for none, or too many mesh triangles."""
  vis = []
  n_mesh_faces = 0
  for g in range(m.ngeom):
    typ = int(m.geom_type[g])
    if typ > MESH or int(m.geom_bodyid[g]) in excluded:
      continue
    if min(max(int(m.geom_group[g]), 0), mujoco.mjNGROUP - 1) not in groups:
      continue
    if _geom_colour(m, g)[0][3] == 0:
      continue
    if typ == MESH:
      n_mesh_faces += int(m.mesh_facenum[m.geom_dataid[g]])
    vis.append(g)
  if not vis:
    raise ConfigError('renderer: no geom is visible to this camera: every geom is '
                      'excluded (exclude_bodies), outside geom_groups or transparent')
  if n_mesh_faces > max_mesh_faces:
    raise ConfigError(f'renderer: the visible meshes have {n_mesh_faces} triangles, more '
                      f'than max_mesh_faces={max_mesh_faces} (meshes are cast by brute '
                      'force); raise the limit, or hide them with exclude_bodies or '
                      'geom_groups')
  return sorted(vis, key=lambda g: (int(m.geom_type[g]), g))


# ------------------------------------------------------------------- geom table
def _planar_map(typ: int, size, rep, uni: bool) -> list[float]:
  """(A0, B0, A1, B1) of planes and height fields, as MuJoCo maps them: explicit
  coordinates on finite planes, texgen otherwise."""
  coef = []
  for k, sign in ((0, 1.0), (1, -1.0)):
    r = rep[k]
    if typ == PLANE and size[k] > 0:
      reff = r * size[k] if uni else r
      coef += [sign * reff / (2 * size[k]), reff / 2]
    else:
      scl = r if (uni or typ == PLANE) else r / max(size[k], 1e-15)
      coef += [sign * 0.5 * scl, -0.5]
  return coef


def _geom_row(m, g: int, tex_index: dict) -> dict:
  """Geom g's named `Rows` fields (numpy); registers its mapped texture in tex_index."""
  typ = int(m.geom_type[g])
  rgba, mat = _geom_colour(m, g)
  size = np.array(m.geom_size[g], np.float64)
  if typ == HFIELD:
    size = np.array(m.hfield_size[m.geom_dataid[g]][:3], np.float64)
  row = dict(type=typ, size=size, emission=0.0, texture=-1, texmode=TEX_NONE,
             texrepeat=(0.0, 0.0), texuniform=0.0, planar=(0.0,) * 4)
  t = -1
  if mat >= 0:
    row['emission'] = m.mat_emission[mat]
    t = int(np.asarray(m.mat_texid[mat]).reshape(-1)[
        int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
  if t >= 0:
    rep = np.array(m.mat_texrepeat[mat], np.float64)
    uni = bool(m.mat_texuniform[mat])
    mapped = int(m.tex_type[t]) == int(mujoco.mjtTexture.mjTEXTURE_2D) and \
        typ in (PLANE, BOX, HFIELD)
    if not mapped:
      # No mapping we reproduce (curved geoms, cube textures): use its mean colour.
      rgba = rgba.copy()
      rgba[:3] *= textures_lib.model_texture(m, t).reshape(-1, 3).mean(0)
    else:
      row.update(texture=tex_index.setdefault(t, len(tex_index)), texrepeat=rep,
                 texuniform=float(uni))
      if typ == BOX:
        row['texmode'] = TEX_BOX
      else:
        row.update(texmode=TEX_PLANAR, planar=_planar_map(typ, size, rep, uni))
  row['rgba'] = rgba
  return row


def geom_table(m, vis: list[int]) -> tuple[Geoms, list[int]]:
  """The `Geoms` of visible geoms `vis`, and the model textures they map (in the
  order of their texture index)."""
  tex_index = {}
  params = np.stack([_pack(_geom_row(m, g, tex_index)) for g in vis])
  geoms = Geoms(ids=jnp.asarray(np.array(vis, np.int32)), params=jnp.asarray(params),
                model_ids=tuple(vis), types=tuple(int(m.geom_type[g]) for g in vis),
                bodies=tuple(int(m.geom_bodyid[g]) for g in vis))
  return geoms, list(tex_index)


def _hfields(m, vis: list[int]) -> tuple[HField, ...]:
  """An `HField` per visible height field (`vis`: model geom ids, `Geoms` order)."""
  out = []
  for i, g in enumerate(vis):
    if int(m.geom_type[g]) == HFIELD:
      h = int(m.geom_dataid[g])
      nr, nc = int(m.hfield_nrow[h]), int(m.hfield_ncol[h])
      adr = int(m.hfield_adr[h])
      data = np.asarray(m.hfield_data[adr:adr + nr * nc], np.float32).reshape(nr, nc)
      out.append(HField(data=jnp.asarray(data), vis=i,
                        size=tuple(float(x) for x in m.hfield_size[h])))
  return tuple(out)


def _meshes(m, vis: list[int]) -> tuple[Mesh, ...]:
  """A `Mesh` per visible mesh geom (`vis`: model geom ids, `Geoms` order)."""
  out = []
  for i, g in enumerate(vis):
    if int(m.geom_type[g]) == MESH:
      mid = int(m.geom_dataid[g])
      va, fa, fn = int(m.mesh_vertadr[mid]), int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
      vert = np.asarray(m.mesh_vert[va:va + int(m.mesh_vertnum[mid])], np.float32)
      face = np.asarray(m.mesh_face[fa:fa + fn])
      out.append(Mesh(tri=jnp.asarray(vert[face]), vis=i))
  return tuple(out)


def build_scene(m, vis: list[int]) -> tuple[Scene, bool]:
  """The `Scene` of visible geoms `vis` (from `visible_geoms`), and whether any of
  them maps a texture."""
  geoms, tex_used = geom_table(m, vis)
  scene = Scene(
      geoms=geoms, textures=textures_lib.texture_table(m, tex_used),
      hfields=_hfields(m, vis), meshes=_meshes(m, vis),
      body_rootid=tuple(int(b) for b in m.body_rootid),
      site_names=tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or ''
                       for s in range(m.nsite)),
      site_bodyid=tuple(int(b) for b in m.site_bodyid))
  return scene, bool(tex_used)


# ---------------------------------------------------------------------- lighting
def lights(m) -> tuple[Light, ...]:
  """The model's active lights (MuJoCo positions them in their body's frame)."""
  out = []
  for l in range(m.nlight):
    typ = int(m.light_type[l]) if hasattr(m, 'light_type') else (
        DIRECTIONAL if m.light_directional[l] else SPOT)
    if not m.light_active[l] or typ not in (SPOT, DIRECTIONAL, POINT):
      continue
    fixed = int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED)
    if hasattr(m, 'light_mode') and int(m.light_mode[l]) != fixed:
      # mjx.Data has no light poses: a tracking or targeting light is placed as if
      # fixed to its body, where MuJoCo moves it. (stacklevel: Renderer.build's caller)
      warnings.warn(f'renderer: light {l} has mode {int(m.light_mode[l])} (track or target); '
                    'it is rendered as fixed to its body', stacklevel=3)
    vec = lambda a: tuple(map(float, a[l]))
    out.append(Light(typ, int(m.light_bodyid[l]), vec(m.light_pos), vec(m.light_dir),
                     vec(m.light_ambient), vec(m.light_diffuse), vec(m.light_attenuation),
                     float(m.light_cutoff[l]), float(m.light_exponent[l])))
  return tuple(out)


def headlight(m, enabled: bool) -> Headlight | None:
  """The model's headlight, None where disabled or the model switches it off."""
  if not enabled or int(m.vis.headlight.active) == 0:
    return None
  return Headlight(tuple(map(float, m.vis.headlight.ambient)),
                   tuple(map(float, m.vis.headlight.diffuse)))


def background(m) -> tuple[float, float, float]:
  """The mean colour of the model's skybox texture, black without one (as
  `mujoco.Renderer`)."""
  for t in range(m.ntex):
    if int(m.tex_type[t]) == int(mujoco.mjtTexture.mjTEXTURE_SKYBOX):
      return tuple(float(c) for c in textures_lib.model_texture(m, t).reshape(-1, 3).mean(0))
  return (0.0, 0.0, 0.0)
