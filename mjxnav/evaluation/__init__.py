"""The paper's evaluation: the table, its statistics, sweeps and pictures.

`eval_table` compares, on one course and in one jitted sweep (`engine.make_evaluator`):
  meta-policy (learned)   the meta DQN's greedy choice every N steps
  hand-crafted            the env's switchers (`mjxnav.baselines.handcrafted_selectors`):
                          the true region label -> policy; on Turtlebot courses also the
                          label one meta-step of driving ahead and, from RGB frames, the
                          switcher by sight; on turtlebot-dynamic, yield-on-threat
  low-level (compound)    one policy trained directly on the compound course (optional)
  pi1 alone, pi2 alone    each elementary policy on the whole course
and writes `table.md`, `results.json`, `episodes.npz` (every episode's outcome),
`activation_map.png`, a video and, on Turtlebot courses, `episode_ends.png` with a
table of the blocks each row's episodes got into. `sweep_layouts` plays the same rows on
other layouts (layouts no policy trained on), `sweep_n` at other meta-step lengths.

Modules: `engine` (the jitted sweeps), `result` (EvalResult), `stats` (intervals,
paired differences, pooling, blocks reached), `tables` (markdown), `plots` (maps,
videos, sweep plots), `rows` (the rows' names), `build` (policies, meta-envs and the
table's rows from specs), `cache` (results read back instead of run again), `sweeps`
(the table and the sweeps as commands run them).
"""

from mjxnav.evaluation.build import (build, build_meta_env, eval_env_kwargs, learned_selector,
                                     load_low_level, policy_names, read_meta_spec,
                                     rebuild_meta_env, resolve_run_dir)
from mjxnav.evaluation.cache import fingerprint, write_episodes
from mjxnav.evaluation.engine import make_evaluator, make_n_sweep
from mjxnav.evaluation.plots import write_activation_maps, write_episode_ends, write_episode_video
from mjxnav.evaluation.result import EvalResult, concat_results
from mjxnav.evaluation.rows import (HANDCRAFTED, HANDCRAFTED_AHEAD, HANDCRAFTED_SIGHT, LEARNED,
                                    SINGLE, check_sweep_policies, keep_policies, short_name)
from mjxnav.evaluation.stats import (across_layouts, paired_against, paired_difference,
                                     pool_paired, reached_blocks)
from mjxnav.evaluation.sweeps import (check_course_seeds, combine_layouts, eval_table,
                                      sweep_layouts, sweep_n)
from mjxnav.evaluation.tables import format_paired, format_reached, format_table
