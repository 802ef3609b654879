#!/usr/bin/env bash
# The Turtlebot reproduction split over three device calls of < 10 minutes each, on one
# machine kept warm between them (runs/ persists), or on a fresh one: call 2 and 3 then
# unpack the run directories that earlier calls returned, carried in .carry/.
#   part 1: pi1, pi2, single (MIN minutes each)  -> $OUT/pi1.tgz pi2.tgz single.tgz
#   (REP_ARGS="--set eval_every=..." passes extra options to every stage)
#   part 2: the meta-policy, eval-table          -> $OUT/meta.tgz table.tgz
#   part one: pi1, pi2, meta, table without the single policy; part 1s: single + table
#   part seed: a replicate (SEED=k) of single, meta, table over the shipped pi1, pi2
#   part table: the table and held-out layouts again over carried meta and single runs
#   part 3: the benchmark                        -> $OUT/bench_render.json
#   part diag: renderer variants and kernels, training f32 vs bf16 -> $OUT/diag.tgz
#   part perf: the renderer against its previous version, the benchmark, training at
#              2k vs 8k envs -> $OUT/perf.tgz
#   part fused: the fused Pallas shading kernel against the XLA shading -> $OUT/fused.tgz
#   part smalln: a meta-policy trained at a short meta-step (NM, default 2) over the
#              shipped pi1, pi2, against the sight switcher -> $OUT/meta.tgz table.tgz
#   part confirm: the fused kernel at its default against per-pixel mjx.ray in one
#              benchmark run, and its block-size variants -> $OUT/confirm.tgz
#   part shipped: the shipped meta-policy, sight switcher and single policy at N = 1
#              over EVAL_EPS episodes, then twice more with deterministic GPU ops
#              (DET_RUNS= skips those)
#              -> $OUT/shipped.tgz
#   part layouts: the shipped meta-policy, sight switcher and single policy at N = 1 on
#              unseen layouts SEEDS (default 1-12), LAYOUT_EPS (1000) episodes each, one
#              compilation for all of them; stops at LAYOUTS_S (540) s keeping the
#              layouts it finished -> $OUT/layouts.tgz
#   part pool: a meta-policy trained on a pool of layouts (POOL, default 100-131; one
#              drawn per episode) over the shipped pi1, pi2 at N = NM (2) for META_MIN
#              (3) minutes (FLIP=1: mirrored replay; SEED=k: training seed k), then
#              its table on layout 0 and held-out layouts HELD (1-6)
#              -> $OUT/meta.tgz table.tgz (compare with part layouts' shipped meta-policy)
#   part hexapod: the hexapod meta-policy over the fast and high gaits from its camera
#              (HEX_MIN minutes), then its table over HEX_EPS episodes -> $OUT/hexapod.tgz
source experiments/gpu/session1.sh none
R=${R:-runs/repro}
mkdir -p $R
log=$OUT/log.txt
# (A replicate trains its own: carried runs, which a warm machine keeps, stay packed.)
for t in .carry/*.tgz; do
  [[ -e $t && ${1:-} != seed ]] || continue
  p=$(basename $t .tgz); [[ -d $R/$p ]] || { echo "unpacking carried $p"; tar xzf $t -C $R; }
done
# PY_TIMEOUT=S bounds one stage's process (the pipeline still returns what it printed).
py() { PYTHONUNBUFFERED=1 ${PY_TIMEOUT:+timeout $PY_TIMEOUT} python3 "$@" 2>&1 | stdbuf -oL tr '\r' '\n' | grep --line-buffered -v '^ *$' \
       | grep --line-buffered -v '%|' | tee -a $log | tail -${TAILN:-25}; }
rep() { py experiments/reproduce_turtlebot.py --out $R --preset gpu --no-video ${REP_ARGS:-} "$@"; }
# Only the best checkpoint travels (last = params + target + Adam: ~27 MB, over $OUT's 16 MB a file).
pack() { for p in "$@"; do tar czf $OUT/$p.tgz -C $R --exclude="$p/tb" --exclude="$p/checkpoints/last" $p; done; cp $R/timings.json $OUT/; }
# The meta-policy (META_MIN minutes, default $1), then the 1000-episode table and the
# held-out layouts (REP_ARGS="--heldout" skips them; SWEEP= adds the N sweep), packed.
# With TABLE_BY=S the table stage stops S s after the call began, keeping what it wrote.
meta_table() {
  rep --stages meta --minutes-per-policy ${META_MIN:-$1}
  pack meta
  TAILN=40 PY_TIMEOUT=${TABLE_BY:+$((TABLE_BY - SECONDS))} rep --stages table ${SWEEP---no-sweep}
  tar czf $OUT/table.tgz -C $R table timings.json
}
case ${1:?part} in
  1) # pi1, pi2 and the single compound policy (or those LOW names), MIN minutes each,
     # each packed when done
     for p in ${LOW:-pi1 pi2 single}; do
       rep --stages low --low-runs $p --low-steps 60000000 --minutes-per-policy ${MIN:-2.0}
       pack $p
     done ;;
  2) # the meta-policy and the table (meta_table)
     meta_table 2.6 ;;
  rest) # after part 1 with LOW="pi1 pi2": the single compound policy (MIN minutes), then
     # meta_table in the same call; the table stage stops at REST_S (580) s
     rep --stages low --low-runs single --low-steps 60000000 --minutes-per-policy ${MIN:-2.0}
     pack single
     TABLE_BY=${REST_S:-580} meta_table 1.4 ;;
  one) # short of device time: pi1, pi2, the meta-policy and the table in one call (no
     # single compound policy; part 1s adds it and the table again)
     for p in pi1 pi2; do
       rep --stages low --low-runs $p --low-steps 60000000 --minutes-per-policy ${MIN:-1.6}
       pack $p
     done
     rep --stages meta --minutes-per-policy ${META_MIN:-1.6}
     pack meta
     TAILN=40 rep --stages table --no-sweep --no-single
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  1s) # after part one: the single compound policy, then the full table
     rep --stages low --low-runs single --low-steps 60000000 --minutes-per-policy ${MIN:-1.6}
     pack single
     TAILN=40 rep --stages table ${SWEEP---no-sweep}
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  seed) # a replicate over the shipped pi1 and pi2 (SEED=k): the single compound policy
     # and the meta-policy from seeds 100k+3 and 100k (MIN and META_MIN minutes, default
     # 1.0), then the table and the held-out layouts, stopped at REST_S (580) s
     for p in pi1 pi2; do [[ -d $R/$p ]] || cp -r mjxnav/assets/turtlebot/$p $R/; done
     REP_ARGS="${REP_ARGS:-} --seed ${SEED:?replicate number}"
     rep --stages low --low-runs single --low-steps 60000000 --minutes-per-policy ${MIN:-1.0}
     pack single
     TABLE_BY=${REST_S:-580} meta_table 1.0 ;;
  smalln) # the meta-policy at N = NM (default 2) over the shipped pi1 and pi2, for
     # META_MIN (2.5) minutes, evaluated every META_EVAL meta-steps (FLIP=1: with mirrored
     # replay, augment_hflip=0,1; FROM_START=1: those evaluations, which keep the best
     # checkpoint, start at the course's start as the table's do); then at that N the
     # table and the held-out layouts without a single policy, then the N sweep
     # (SWEEP_NS, default 1 2 10); the table stage stops at REST_S (580) s
     for p in pi1 pi2; do [[ -d $R/$p ]] || cp -r mjxnav/assets/turtlebot/$p $R/; done
     REP_ARGS="${REP_ARGS:-} --no-single --n-steps ${NM:-2} --sweep ${SWEEP_NS:-1 2 10}"
     rep --stages meta --minutes-per-policy ${META_MIN:-2.5} --meta-set eval_every=${META_EVAL:-300000} \
       ${FLIP:+--meta-set augment_hflip=0,1} ${FROM_START:+--meta-eval-from-start}
     pack meta
     TAILN=40 PY_TIMEOUT=$((${REST_S:-580} - SECONDS)) rep --stages table
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  pool) # see the header; the table stage stops at REST_S (580) s
     for p in pi1 pi2; do [[ -d $R/$p ]] || cp -r mjxnav/assets/turtlebot/$p $R/; done
     REP_ARGS="${REP_ARGS:-} --no-single --n-steps ${NM:-2} --no-sweep --heldout ${HELD:-1 2 3 4 5 6}"
     rep --stages meta --minutes-per-policy ${META_MIN:-3} --meta-set eval_every=${META_EVAL:-300000} \
       --meta-eval-from-start --meta-pool ${POOL:-$(seq -s ' ' 100 131)} \
       ${FLIP:+--meta-set augment_hflip=0,1} ${SEED:+--seed $SEED}
     pack meta
     TAILN=40 PY_TIMEOUT=$((${REST_S:-580} - SECONDS)) rep --stages table
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  table) # the table and the held-out layouts again over carried meta and single runs
     # (.carry/meta.tgz, single.tgz) and the shipped pi1 and pi2
     for p in pi1 pi2; do [[ -d $R/$p ]] || cp -r mjxnav/assets/turtlebot/$p $R/; done
     TAILN=40 rep --stages table ${SWEEP---no-sweep}
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  3) timeout ${BENCH_S:-150} python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs 2048 8192 \
       --sections physics render --json $OUT/bench_render.json 2>&1 | tail -12 ;;
  bench) # short of device time: the benchmark, a 1-minute pi1 training (throughput and the
     # physics-fault count at highest matmul precision), hexapod physics
     timeout ${BENCH_S:-170} python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs 2048 8192 \
       --sections physics render --json $OUT/bench_render.json 2>&1 | tail -14
     rep --stages low --low-runs pi1 --minutes-per-policy ${MIN:-1.0}
     cp $R/pi1/metrics.jsonl $OUT/metrics_pi1.jsonl
     timeout ${HEX_S:-80} python3 -m mjxnav.cli bench --env hexapod-terrain \
       --num-envs 2048 --sections physics --json $OUT/bench_hexapod.json 2>&1 | tail -6 ;;
  diag) # where the time goes: the renderer's variants and kernels, training with the
     # network in float32 vs bfloat16 -> $OUT/diag.tgz
     D=/tmp/diag; mkdir -p $D
     timeout ${PROF_S:-150} python3 experiments/render_profile.py --num-envs 2048 16384 \
       --json $D/render_profile.json --hlo $D/render_hlo.txt 2>&1 | tail -40
     for dt in float32 bfloat16; do
       timeout ${TRAIN_S:-100} python3 -m mjxnav.cli bench --env turtlebot-env1 --num-envs 2048 \
         --sections train --set batch_size=512 --set updates_per_iteration=4 \
         --set compute_dtype=$dt --json $D/bench_train_$dt.json 2>&1 | tail -4
     done
     gzip $D/render_hlo.txt; tar czf $OUT/diag.tgz -C /tmp diag ;;
  fused) # the fused Pallas shading kernel (mjxnav/renderer_pallas.py): its tests on the
     # GPU, the renderer's variants with and without it (and whether the frames agree),
     # the benchmark with the env's camera shaded by it (rows for both shadings), and
     # training at 8,192 envs with each shading -> $OUT/fused.tgz (PROF=0 / TRAIN=0 skip
     # the profile / the training)
     D=/tmp/fused; mkdir -p $D
     JAX_PLATFORMS=cuda timeout ${TEST_S:-120} python3 -m pytest -q -p no:cacheprovider \
       tests/test_renderer.py -k fused 2>&1 | tail -${TESTN:-6} | tee $D/tests.txt
     [[ ${PROF:-1} == 0 ]] || timeout ${PROF_S:-200} python3 experiments/render_profile.py --num-envs ${PROF_ENVS:-2048 8192 16384 32768} \
       --repeats 10 --json $D/render_profile.json 2>&1 | grep -v "kB/frame" | tail -60
     # The env's camera shaded by the kernel; if that fails here, by the XLA shading.
     for sh in pallas xla; do [[ -f $D/bench_render.json ]] && break
       timeout ${BENCH_S:-200} python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs ${BENCH_ENVS:-2048 8192} \
         --sections ${BENCH_SECTIONS:-physics env render} --env-set render_shading=$sh --json $D/bench_render.json 2>&1 | tail -12
     done
     [[ ${TRAIN:-1} == 0 ]] || for sh in pallas xla; do
       timeout ${TRAIN_S:-90} python3 -m mjxnav.cli bench --env turtlebot-env1 --num-envs 8192 \
         --sections train --set batch_size=2048 --set updates_per_iteration=4 \
         --env-set render_shading=$sh --json $D/bench_train_$sh.json 2>&1 | tail -3
     done
     tar czf $OUT/fused.tgz -C /tmp fused ;;
  confirm) # the fused kernel's tests, its variants against the XLA shading, and the
     # benchmark at the default shading (the kernel on a GPU) against mjx.ray
     D=/tmp/confirm; mkdir -p $D
     [[ ${TEST_S:-90} == 0 ]] || JAX_PLATFORMS=cuda timeout ${TEST_S:-90} python3 -m pytest -q -p no:cacheprovider \
       tests/test_renderer.py -k fused 2>&1 | tail -4 | tee $D/tests.txt
     timeout ${PROF_S:-200} python3 experiments/render_profile.py --num-envs ${PROF_ENVS:-8192 32768} \
       --variants ${VARIANTS:-full fused fused_rows4 fused_rows16 fused_warps2 fused_channels} \
       --repeats 10 --json $D/render_profile.json 2>&1 | grep -v "kB/frame" | tail -30
     timeout ${BENCH_S:-240} python3 -m mjxnav.cli bench --env turtlebot-compound \
       --num-envs ${BENCH_ENVS:-8192 32768} --sections physics env render --json $D/bench.json 2>&1 | tail -14
     tar czf $OUT/confirm.tgz -C /tmp confirm ;;
  hexapod) # the CPU run's settings (docs/RESULTS.md, Hexapod) scaled to HEX_ENVS envs
     H=$R/hexapod; CAM="--env-set width=32 --env-set height=24"
     py -m mjxnav.cli train-meta --env hexapod-terrain $CAM --low fast high --n-steps 10 \
       --out $H/meta --num-envs ${HEX_ENVS:-512} --steps ${HEX_STEPS:-400000} \
       --time-limit ${HEX_MIN:-3} --no-progress --set replay_size=200000 --set burn_in=5000 \
       --set epsilon_decay_steps=${HEX_DECAY:-60000} --set batch_size=256 \
       --set updates_per_iteration=4 --set learning_rate=0.0005 --set target_update_period=200 \
       --set eval_episodes=256 --set eval_every=${HEX_EVAL:-40000} --set iterations_per_chunk=10
     PY_TIMEOUT=${HEX_TABLE_S:-300} py -m mjxnav.cli eval-table --env hexapod-terrain $CAM \
       --meta $H/meta --episodes ${HEX_EPS:-1000} --no-video --out $H/table
     tar czf $OUT/hexapod.tgz -C $R --exclude=hexapod/meta/checkpoints/last --exclude=hexapod/meta/tb hexapod ;;
  shipped) # the shipped seed-3 meta-policy (N = 2) evaluated at N = 1 against the sight
     # switcher and the shipped single policy: once, then twice with deterministic ops
     D=/tmp/shipped; mkdir -p $D
     ev() { timeout ${EVAL_S:-200} python3 -m mjxnav.cli eval-table --env turtlebot-compound \
       --meta mjxnav/assets/turtlebot/meta_n2 --single mjxnav/assets/turtlebot/single \
       --n-steps 1 --policies learned sight single --no-video "$@" 2>&1 | tail -28; }
     ev --episodes ${EVAL_EPS:-4000} --seed 2 --out $D/n1
     for k in ${DET_RUNS-1 2}; do XLA_FLAGS=--xla_gpu_deterministic_ops=true \
       ev --episodes ${DET_EPS:-1000} --seed 0 --out $D/n1_det$k; done
     tar czf $OUT/shipped.tgz -C /tmp shipped ;;
  layouts) # see the header; layouts/ keeps each finished layout's episodes
     D=/tmp/layouts; mkdir -p $D
     timeout ${LAYOUTS_S:-540} python3 -m mjxnav.cli eval-table --env turtlebot-compound \
       --meta mjxnav/assets/turtlebot/meta_n2 --single mjxnav/assets/turtlebot/single \
       --n-steps 1 --policies learned sight single --no-video --episodes ${LAYOUT_EPS:-1000} --sweep-episodes ${LAYOUT_EPS:-1000} \
       --course-seeds ${SEEDS:-1 2 3 4 5 6 7 8 9 10 11 12} --out $D/n1 2>&1 | tail -40
     tar czf $OUT/layouts.tgz -C /tmp layouts ;;
  perf) # the renderer's variants (and, if an earlier renderer.py was copied to
     # experiments/_baseline_renderer.py for the call, that version's in the same run),
     # the benchmark's physics/env/render sections, and (unless TRAIN=0) training at
     # 2,048 envs (B 512) against 8,192 envs (B 2,048), both at replay ratio 1
     # -> $OUT/perf.tgz
     D=/tmp/perf; mkdir -p $D
     base=; [[ -f experiments/_baseline_renderer.py ]] && base="--baseline experiments._baseline_renderer"
     timeout ${PROF_S:-150} python3 experiments/render_profile.py --num-envs ${PROF_ENVS:-2048 16384} $base \
       --json $D/render_profile.json --hlo $D/render_hlo.txt 2>&1 | grep -v "kB/frame" | tail -30
     timeout ${BENCH_S:-170} python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs 2048 8192 \
       --sections physics env render --json $D/bench_render.json 2>&1 | tail -10
     [[ ${TRAIN:-1} == 0 ]] || for cfg in "2048 512" "8192 2048"; do set -- $cfg
       timeout ${TRAIN_S:-100} python3 -m mjxnav.cli bench --env turtlebot-env1 --num-envs $1 \
         --sections train --set batch_size=$2 --set updates_per_iteration=4 \
         --json $D/bench_train_$1.json 2>&1 | tail -3
     done
     gzip $D/render_hlo*.txt; tar czf $OUT/perf.tgz -C /tmp perf ;;
esac
ls -la $OUT
