#!/usr/bin/env bash
# The Turtlebot reproduction split over three device calls of < 10 minutes each, on one
# machine kept warm between them (runs/ persists), or on a fresh one: call 2 and 3 then
# unpack the run directories that earlier calls returned, carried in .carry/.
#   part 1: pi1 and pi2 (MIN minutes each)      -> $OUT/pi1.tgz pi2.tgz
#   part 2: single, the meta-policy, eval-table -> $OUT/single.tgz meta.tgz table.tgz
#   part 2b: the meta-policy and eval-table, no single policy (short of device time)
#   part one: pi1, pi2, the meta-policy and eval-table in one call (no single policy)
#   part 3: the benchmark                       -> $OUT/bench_render.json
source experiments/gpu/session1.sh none
R=runs/repro
mkdir -p $R
log=$OUT/log.txt
for t in .carry/*.tgz; do
  [[ -e $t ]] || continue
  p=$(basename $t .tgz); [[ -d $R/$p ]] || { echo "unpacking carried $p"; tar xzf $t -C $R; }
done
py() { python3 "$@" 2>&1 | tr '\r' '\n' | grep -v '^ *$' | grep -v '%|' | tee -a $log | tail -${TAILN:-25}; }
rep() { py experiments/reproduce_turtlebot.py --out $R --preset gpu --no-video "$@"; }
pack() { for p in "$@"; do tar czf $OUT/$p.tgz -C $R --exclude="$p/tb" $p; done; cp $R/timings.json $OUT/; }
case ${1:?part} in
  1) rep --stages low --low-runs pi1 pi2 --low-steps 60000000 --minutes-per-policy ${MIN:-3.6}
     pack pi1 pi2 ;;
  2) rep --stages low --low-runs single --low-steps 60000000 --minutes-per-policy ${MIN:-3.6}
     rep --stages meta --meta-steps 5000000 --minutes-per-policy ${META_MIN:-3}
     pack single meta
     TAILN=40 rep --stages table --no-sweep
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  2b) # when device time is short: no single compound policy
     rep --stages meta --meta-steps 5000000 --minutes-per-policy ${META_MIN:-1.5}
     pack meta
     TAILN=40 rep --stages table --no-sweep --no-single
     tar czf $OUT/table.tgz -C $R table timings.json ;;
  one) # everything but the single policy in one call (MIN per low-level policy)
     rep --stages low --low-runs pi1 pi2 --low-steps 60000000 --minutes-per-policy ${MIN:-2.3}
     pack pi1 pi2
     rep --stages meta --meta-steps 5000000 --minutes-per-policy ${META_MIN:-1.2}
     pack meta
     TAILN=40 rep --stages table --no-sweep --no-single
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
esac
ls -la $OUT
