"""Reusable measurement tools beside the library (each has its own `--help`).

Run them from the repository root as modules, with mjxnav installed (`pip install -e .`):

    python -m experiments.NAME --help

  bench_render         Renderer.render vs per-pixel mjx.ray, frames/s (docs/RENDERER.md)
  render_gallery       side-by-side PNGs: this renderer vs mujoco.Renderer
  render_profile       where the renderer's time goes: variants timed, the compiled kernels
  scaling_bench        DQN training throughput against the device count (docs/SCALING.md)
  dynamic_run          the dynamic-obstacle task end to end, with stage times (docs/DYNAMIC.md)
  hexapod_gaits        the hexapod's CPG gaits and a hand-made switcher (docs/HEXAPOD.md)
  hexapod_placements   a hexapod meta-policy on block placements it did not train on

render_gallery and render_profile use bench_render's scenes (`from experiments import
bench_render`), so they run only as modules; the others also run as
`python experiments/NAME.py`.
"""
