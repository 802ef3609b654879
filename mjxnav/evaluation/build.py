"""From specs to objects: low-level policies, meta-envs and the table's rows.

A low-level policy spec is a name the env's robot has (`baselines.named_policies`: the
hexapod's gaits, the dynamic Turtlebot's scripted behaviours) or a run directory of a
trained Q-network; a meta-env is a `hier.MetaSpec` (a train-meta run's meta_env.json).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping, Sequence

import jax

from mjxnav import baselines, dqn, envs
from mjxnav.envs.base import observation_spec
from mjxnav.errors import CheckpointError, ConfigError
from mjxnav.evaluation.rows import LEARNED, SINGLE, keep_policies
from mjxnav.hier import LowLevelPolicy, MetaEnv, MetaSpec, greedy_selector

_REPO = Path(__file__).resolve().parent.parent.parent


def resolve_run_dir(path: str) -> str:
  """`path`, or if it does not exist from the working directory but does from the
  repo root, that one: run directories are stored as given (meta_env.json keeps
  'mjxnav/assets/turtlebot/pi1'), so the shipped policies load from anywhere."""
  return str(_REPO / path) if not Path(path).exists() and (_REPO / path).exists() else path


def load_low_level(spec: str, env, name: str | None = None) -> LowLevelPolicy:
  """A low-level policy from its spec: a name `env`'s robot has, or a run directory
  (its greedy policy, checked against the env's observation shape and action count)."""
  named = baselines.named_policies(env)
  if spec in named:
    return named[spec]
  spec = resolve_run_dir(spec)
  if not Path(spec).exists():
    known = f'; this env offers {", ".join(named)}' if named else ''
    raise CheckpointError(f'low-level policy {spec!r} is neither a policy name nor a '
                          f'run directory{known}')
  params, meta = dqn.load_policy(spec)
  dqn.check_compatible(meta, env)
  return dqn.greedy_policy(params, meta, name or Path(spec).name)


def build_meta_env(spec: MetaSpec, loaded: Mapping[str, LowLevelPolicy] | None = None,
                   **meta_options) -> MetaEnv:
  """The `MetaEnv` of `spec` (a run directory in `loaded` takes that policy instead of
  reading its checkpoint again). `meta_options` go to `MetaEnv` (trace_obs, ...). The
  result carries `name` and `spec`."""
  env = envs.make(spec.env, **dict(spec.env_kwargs))
  named = baselines.named_policies(env)
  loaded = {s: p for s, p in (loaded or {}).items() if s not in named}
  policies = [loaded[s] if s in loaded else load_low_level(s, env, n)
              for s, n in zip(spec.low, spec.policy_names)]
  meta = MetaEnv(env, policies, spec.n_steps, **meta_options)
  meta.name = f'meta:{spec.env}'
  meta.spec = spec
  return meta


def rebuild_meta_env(meta: MetaEnv, env_kwargs: Mapping, **meta_options) -> MetaEnv:
  """`meta` again with env options `env_kwargs` on top of its own (e.g. an evaluation
  env's `random_start_fraction=0`), reusing its loaded policies (checkpoints are tens
  of MB; a policy is the same on any env of its obs shape, checked) and taking named
  ones (gaits) from the new env."""
  spec = meta.spec
  new = MetaSpec(env=spec.env, low=spec.low, n_steps=meta.n_steps, names=spec.names,
                 env_kwargs={**spec.env_kwargs, **dict(env_kwargs)},
                 eval_env_kwargs=spec.eval_env_kwargs)
  out = build_meta_env(new, loaded=dict(zip(spec.low, meta.policies)), **meta_options)

  def seen(m):  # num_actions None: continuous (the hexapod's joint targets)
    obs = observation_spec(m.env)
    return obs.shape, obs.dtype, m.env.num_actions

  # The meta-policy reads these observations too: checked whatever the low-level kind.
  have, want = seen(out), seen(meta)
  if have != want:
    raise ConfigError(f'env options {dict(env_kwargs)} change the observation '
                      f'({want[0]} {want[1]} -> {have[0]} {have[1]}) or the '
                      'action count, which the policies were trained on')
  return out


def read_meta_spec(meta_dir: str | Path) -> MetaSpec:
  """A `train-meta` run's `hier.MetaSpec` (its meta_env.json)."""
  path = Path(meta_dir) / 'meta_env.json'
  if not path.exists():
    raise CheckpointError(f'{meta_dir} has no meta_env.json: is it a `mjxnav train-meta` run?')
  try:
    data = json.loads(path.read_text())
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise CheckpointError(f'{path} is corrupt ({type(e).__name__}): delete it and run '
                          '`mjxnav train-meta --resume` with the run\'s --low and --n-steps, '
                          'which writes it again') from None
  missing = [k for k in ('env', 'low', 'n_steps') if not isinstance(data, dict) or k not in data]
  if missing:
    raise CheckpointError(f'{path} lacks {", ".join(missing)}: not a `mjxnav train-meta` run\'s spec')
  return MetaSpec.from_json(data)


def eval_env_kwargs(spec: MetaSpec | None, env_kwargs: Mapping | None) -> dict:
  """The meta-policy's env options (camera size, reward, episode length...) with
  `env_kwargs` (`--env-set`) on top; episodes start at the start of the course, on
  its layout (course_seed), not a training pool's, unless `env_kwargs` say so."""
  trained = {k: v for k, v in (spec.env_kwargs if spec else {}).items()
             if k not in ('random_start_fraction', 'layout_pool')}
  return {**trained, **dict(env_kwargs or {})}


def single_index(low: Sequence[str], single: str | None) -> int | None:
  """Where the single compound policy `single` is one of the low-level policies `low`
  (a meta-policy that may also call it), its index; else None."""
  if not single:
    return None
  same = Path(resolve_run_dir(single)).resolve()
  hits = [i for i, s in enumerate(low) if Path(resolve_run_dir(s)).resolve() == same]
  return hits[0] if hits else None


def policy_names(env, low: Sequence[str], single: str | None = None,
                 names: Sequence[str] | None = None) -> list[str]:
  """The names `build` gives the low-level policies (for maps, legends and the rows
  'NAME alone'): `names` where given; else the robot's named policies keep theirs and
  the others are pi1, pi2... (the meta-policy's choices, in order), but a policy played
  alone (one in `low`) keeps its run directory's name; the single compound policy is
  'compound' (also where it is one of `low`)."""
  named = baselines.named_policies(env)
  shared = single_index(low, single)
  if names:
    own = list(names)
  elif len(low) == 1 and low[0] not in named:
    own = [Path(low[0]).name or 'pi1']
  else:
    own = [s if s in named else f'pi{i + 1}' for i, s in enumerate(low)]
  if shared is not None and not names:
    own[shared] = 'compound'
  return own + (['compound'] if single and shared is None else [])


def learned_selector(meta_dir: str, meta: MetaEnv, num_low: int):
  """The greedy selector of the meta-policy in run directory `meta_dir`."""
  params, info = dqn.load_policy(meta_dir)
  if info['num_actions'] != num_low:
    raise CheckpointError(f'the meta-policy in {meta_dir} picks among '
                          f'{info["num_actions"]} policies, but {num_low} were given')
  dqn.check_compatible({**info, 'num_actions': meta.num_actions}, meta)
  policy = dqn.greedy_policy(params, info)
  return greedy_selector(lambda p, o: policy.network.apply(p, o), params)


def build(env_name: str, low: Sequence[str], n_steps: int, meta_dir: str | None,
          single: str | None = None, env_kwargs: Mapping | None = None,
          table: Sequence[int] | None = None, trace_obs: bool = False,
          trace_info: Sequence[str] = (), policies: Sequence[str] | None = None,
          names: Sequence[str] | None = None, others: Mapping[str, str] | None = None):
  """The combined meta-env and the selectors of the table, in its order: the learned
  meta-policy (`meta_dir`), other learned meta-policies over the same low-level
  policies (`others`: row name -> train-meta run directory), the env's hand-crafted switchers
  (`baselines.handcrafted_selectors`), the single compound policy (`single`) and each
  low-level policy alone; only those named in `policies` (short names,
  `rows.short_name`) when given. A `single` that is also one of `low` (a meta-policy
  over pi1, pi2 and the single policy) is loaded once: its row is the single policy's,
  with no 'NAME alone' row.

  Returns (meta_env, selectors dict, policy_names).
  """
  low = list(low)
  shared = single_index(low, single)
  extra = [single] if single and shared is None else []
  own = tuple(names) if names else tuple(f'pi{i + 1}' for i in range(len(low)))
  spec = MetaSpec(env=env_name, low=tuple(low + extra), n_steps=n_steps,
                  names=own + (('compound',) if extra else ()), env_kwargs=dict(env_kwargs or {}))
  meta = build_meta_env(spec, trace_obs=trace_obs, trace_info=trace_info)
  names = policy_names(meta.env, low, single, names)
  selectors = {}
  if meta_dir:
    selectors[LEARNED] = learned_selector(meta_dir, meta, len(low))
  for row, other in (others or {}).items():
    selectors[row] = learned_selector(other, meta, len(low))
  selectors.update(baselines.handcrafted_selectors(meta.env, low, n_steps, table))
  if single:
    selectors[SINGLE] = baselines.constant_selector(len(low) if shared is None else shared)
  for i, n in enumerate(names[:len(low)]):
    if i != shared:
      selectors[f'{n} alone'] = baselines.constant_selector(i)
  return meta, keep_policies(selectors, policies), names
