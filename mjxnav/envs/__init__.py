"""Environment registry: `make(name, **overrides)` and `registered_envs()`.

Factories are imported lazily so that listing envs stays fast.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable

from mjxnav.errors import ConfigError, UnknownNameError, unknown


@dataclasses.dataclass(frozen=True)
class EnvSpec:
  name: str
  entry_point: str  # "module:callable" returning an env
  summary: str
  kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
  # Its layouts (course seeds) can be data of one compilation: the env takes a
  # `layout_pad` and has `layout_arrays` / `use_layout` (the Turtlebot envs).
  layouts_as_data: bool = False


_REGISTRY: dict[str, EnvSpec] = {}


def register(name: str, entry_point: str, summary: str, *, layouts_as_data: bool = False,
             **kwargs) -> None:
  """Registers an env factory under `name` (`entry_point` is "module:function";
  `kwargs` are the env's options; `layouts_as_data`: see `EnvSpec`)."""
  _REGISTRY[name] = EnvSpec(name, entry_point, summary, kwargs, layouts_as_data)


def registered_envs() -> list[EnvSpec]:
  """All registered envs, sorted by name."""
  return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def spec(name: str) -> EnvSpec:
  if name not in _REGISTRY:
    raise unknown('env', name, _REGISTRY)
  return _REGISTRY[name]


def factory(name: str) -> Callable[..., Any]:
  module, fn = spec(name).entry_point.split(':')
  try:
    mod = importlib.import_module(module)
  except ModuleNotFoundError as e:
    if e.name != module:  # a missing dependency inside the module: a real error
      raise
    raise UnknownNameError(f'env {name!r} is registered but not available in this '
                           f'installation (no module {module}); see `mjxnav envs` for '
                           'the others') from None
  return getattr(mod, fn)


def make(name: str, **overrides):
  """Builds the env registered as `name`; `overrides` replace its config fields."""
  s = spec(name)
  kwargs = {**s.kwargs, **overrides}
  try:
    return factory(name)(**kwargs)
  except TypeError as e:
    raise ConfigError(f'bad options for env {name!r}: {e}') from None


# The built-in envs. Each module documents its config.
register('turtlebot-env1', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, elementary course 1: brick walls, plain floor, long straights',
         course='env1', layouts_as_data=True)
register('turtlebot-env2', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, elementary course 2: black walls, purple floor, tight and winding',
         course='env2', layouts_as_data=True)
register('turtlebot-env1-long', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, course 1 at 48 cells: more layouts to train pi1 on (random starts)',
         course='env1-long', layouts_as_data=True)
register('turtlebot-env2-long', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, course 2 at 48 cells: more layouts to train pi2 on (random starts)',
         course='env2-long', layouts_as_data=True)
register('turtlebot-compound', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, compound course through both themes (3 theme switches)',
         course='compound', layouts_as_data=True)
register('turtlebot-compound-brick', 'mjxnav.envs.turtlebot:make_turtlebot',
         "Turtlebot, the compound course's layouts all in brick (trains pi1 on both layouts)",
         course='compound-brick', layouts_as_data=True)
register('turtlebot-compound-dark', 'mjxnav.envs.turtlebot:make_turtlebot',
         "Turtlebot, the compound course's layouts all dark (trains pi2 on both layouts)",
         course='compound-dark', layouts_as_data=True)
register('turtlebot-tiny', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, a short straight corridor (tests, CPU demos)',
         course='tiny', layouts_as_data=True)
register('turtlebot-tiny-compound', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, a short compound course (CPU demo of the hierarchy)',
         course='tiny-compound', layouts_as_data=True)
register('turtlebot-tiny-compound-brick', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, the short compound course all in brick (tests, CPU)',
         course='tiny-compound-brick', layouts_as_data=True)
register('turtlebot-tiny-compound-dark', 'mjxnav.envs.turtlebot:make_turtlebot',
         'Turtlebot, the short compound course all dark (tests, CPU)',
         course='tiny-compound-dark', layouts_as_data=True)
register('turtlebot-dynamic', 'mjxnav.envs.dynamic:make_dynamic',
         'Turtlebot, LIDAR, wide corridor with static boxes and boxes sliding across it',
         course='dynamic', layouts_as_data=True)
register('turtlebot-dynamic-tiny', 'mjxnav.envs.dynamic:make_dynamic',
         'Turtlebot, LIDAR, a short straight wide corridor, one sliding box (tests, CPU)',
         course='tiny-dynamic', n_moving=1, n_static=0, layouts_as_data=True)
register('hexapod-terrain', 'mjxnav.envs.hexapod:make_hexapod',
         'Hexapod with CPG gaits: flat ground, a tall obstacle, flat ground, goal',
         course='terrain')
register('hexapod-flat', 'mjxnav.envs.hexapod:make_hexapod',
         'Hexapod on flat ground (gait speed, brax PPO smoke test)',
         course='flat')

# Probe envs with known optimal Q-values (DQN tests, see mjxnav/envs/probe.py).
for _kind, _summary in [
    ('constant', 'Probe: one step, reward +1 (Q*=1)'),
    ('obs-reward', 'Probe: one step, obs +-1, reward = obs (Q*(o)=o)'),
    ('discount', 'Probe: two steps, reward 0 then +1 (Q*=gamma, 1)'),
    ('action-reward', 'Probe: one step, two actions, reward -1/+1 (Q*=(-1,+1))'),
    ('obs-action', 'Probe: one step, obs +-1, reward +1 iff the action matches the obs'),
    ('continuing', 'Probe: reward +1 per step, time limit only (Q*=1/(1-gamma))'),
    ('fault', 'Probe: like constant, half the envs end in a NaN physics fault (Q*=1)'),
    ('pixel-corridor', 'Probe: 12x16 RGB pixels, dodge obstacles down a 3-lane corridor'),
    ('spring', 'Probe: a 1-DoF MJX spring (--env-set stiffness=1e6 blows up on a push)'),
]:
  register(f'probe-{_kind}', 'mjxnav.envs.probe:make_probe', _summary, kind=_kind)
del _kind, _summary
