"""The rows of the evaluation table: their names, and picking some of them."""

from __future__ import annotations

from typing import Sequence

from mjxnav import baselines
from mjxnav.errors import ConfigError

LEARNED = 'meta-policy (learned)'
HANDCRAFTED = baselines.REGION
HANDCRAFTED_AHEAD = baselines.AHEAD
HANDCRAFTED_SIGHT = baselines.SIGHT
SINGLE = 'low-level policy (compound env.)'
# The selectors of the N sweep: their rule means the same at every N.
N_FREE = (LEARNED, HANDCRAFTED, HANDCRAFTED_SIGHT)
# Short names of the table's rows (`policies=`, the CLI's --policies); each
# elementary policy's row 'NAME alone' is NAME.
SHORT_NAMES = {LEARNED: 'learned', HANDCRAFTED: 'region', HANDCRAFTED_AHEAD: 'ahead',
               HANDCRAFTED_SIGHT: 'sight', SINGLE: 'single'}


def short_name(selector: str) -> str:
  """The short name of a row of the table ('learned', 'sight', 'pi1', ...)."""
  return SHORT_NAMES.get(selector, selector.removesuffix(' alone'))


def keep_policies(selectors: dict, policies: Sequence[str] | None) -> dict:
  """The selectors named in `policies` (short names), in the table's order; all of
  them for None. The rows run one after another, so a subset is cheaper, and a kept
  row plays the same episodes as in the full table (`engine.make_evaluator`)."""
  if policies is None:
    return selectors
  by_short = {short_name(k): k for k in selectors}
  bad = [p for p in policies if p not in by_short]
  if bad or not policies:
    raise ConfigError(f'unknown policies {", ".join(bad) or "(none given)"}; this table has: '
                      f'{", ".join(by_short)}')
  wanted = set(policies)
  return {k: v for k, v in selectors.items() if short_name(k) in wanted}


def check_sweep_policies(policies: Sequence[str] | None) -> None:
  """Raises ConfigError when `policies` leaves the N sweep none of its selectors."""
  free = [short_name(k) for k in N_FREE]
  if policies is not None and not set(policies) & set(free):
    raise ConfigError(f'the N sweep runs only {", ".join(free)}; --policies names none of them')
