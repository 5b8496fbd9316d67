#!/usr/bin/env bash
# One GPU session's measurements, started in the background on the lent machine (its calls
# last 10 minutes at most; see experiments/device/study.sh for the pattern):
#   bash benchmarks/run_gpu.sh start DIR      install .whl once, run every step below
#   bash benchmarks/run_gpu.sh wait DIR SECS  wait up to SECS, copy what is done to $OUT
# Steps, most wanted first (DIR/progress says which one runs):
#   targets  throughput.py, timed alone: update (10 runs: sac, snac, both as one agent), the
#            trainer at 1x10, 16x10 and 1x64 (1e6-transition buffers each), and a profile of
#            the 16x10 chunk.
#   returns  four trainings at once (returns only; their speeds are shared): hopper and
#            walker2d SAC, 3 seeds x 100k steps, 10 evaluations (not 100: an evaluation of
#            10 episodes of 1000 steps costs seconds), with Brax's solver and the fast one.
#   brax     Brax's SAC with 1 env, alone, its ratios against the targets step's rows.
#   cmdbuf   the update and the 16x10 row again with XLA's loops and conditionals recorded
#            into CUDA graphs (XLA_FLAGS below), against the targets step's figures.
#   td3      humanoid td3 and sn_td3 side by side, 5 seeds each, 200k steps.
#   sharding benchmarks/sharding.py: the sharded program on this one device against the
#            plain one (humanoid, sac+snac, 5 seeds, 16 envs), alone.
set -uo pipefail
cmd=$1 dir=$2
site=/tmp/site
export PYTHONPATH=$PWD:$site PYTHONUNBUFFERED=1
case $cmd in
  start)
    if [ ! -d $site ]; then
      python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target $site .whl/*.whl || exit 1
    fi
    mkdir -p "$dir"
    { nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
      git rev-parse HEAD 2>/dev/null; date -u; } > "$dir/machine.txt"
    setsid nohup bash "$0" steps "$dir" > "$dir/steps.log" 2>&1 < /dev/null &
    sleep 2; cat "$dir/machine.txt";;
  steps)
    echo "targets $(date +%T)" >> "$dir/progress"
    XLA_PYTHON_CLIENT_MEM_FRACTION=.95 python3 benchmarks/throughput.py --part update \
      --update-runs 10 --part ours --ours 1x10,16x10,1x64 --full-buffers --part profile \
      --keep-trace "$dir/trace.json.gz" --out "$dir/targets" > "$dir/targets.log" 2>&1
    echo "returns $(date +%T) (targets rc=$?)" >> "$dir/progress"
    # Hopper and walker2d with the fast solver: FAST_SOLVER_ENVS widened for these runs only.
    fast="import sys; from snac_jax import envs, cli
envs.FAST_SOLVER_ENVS = ('halfcheetah', 'hopper', 'walker2d'); sys.exit(cli.main())"
    common=(--algo sac --seeds 3 --steps 100000 --num-envs 16 --eval-every 10000
      --checkpoint-every 0)
    export XLA_PYTHON_CLIENT_PREALLOCATE=false
    for env in hopper walker2d; do
      python3 experiments/run.py --env $env "${common[@]}" --brax-solver \
        --out "$dir/solver/$env-brax" > "$dir/$env-brax.log" 2>&1 &
      python3 -c "$fast" --env $env "${common[@]}" \
        --out "$dir/solver/$env-fast" > "$dir/$env-fast.log" 2>&1 &
    done
    wait
    unset XLA_PYTHON_CLIENT_PREALLOCATE
    echo "brax $(date +%T)" >> "$dir/progress"
    merge=(); [ -f "$dir/targets/throughput.json" ] && merge=(--merge "$dir/targets/throughput.json")
    python3 benchmarks/throughput.py --part brax --brax-envs 1 "${merge[@]}" --out "$dir/brax" \
      > "$dir/brax.log" 2>&1
    echo "cmdbuf $(date +%T) (brax rc=$?)" >> "$dir/progress"
    XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL timeout 400 python3 \
      benchmarks/throughput.py --part update --update-runs 10 --part ours --ours 16x10 \
      --out "$dir/cmdbuf" > "$dir/cmdbuf.log" 2>&1
    echo "td3 $(date +%T) (cmdbuf rc=$?)" >> "$dir/progress"
    python3 experiments/run.py --env humanoid --algo td3,sn_td3 --seeds 5 --steps 200000 \
      --num-envs 16 --eval-every 20000 --checkpoint-every 0 --out "$dir/td3" \
      > "$dir/td3.log" 2>&1
    echo "sharding $(date +%T) (td3 rc=$?)" >> "$dir/progress"
    python3 benchmarks/sharding.py --out "$dir/targets" > "$dir/sharding.log" 2>&1
    echo "done $(date +%T) (sharding rc=$?)" >> "$dir/progress";;
  wait)
    end=$((SECONDS + $3))
    while [ $SECONDS -lt $end ] && ! grep -q '^done' "$dir/progress" 2>/dev/null; do sleep 5; done
    cat "$dir/progress"
    cp "$dir/targets/throughput.json" "$OUT/targets.json" 2>/dev/null
    cp "$dir/brax/throughput.json" "$OUT/brax.json" 2>/dev/null
    cp "$dir/cmdbuf/throughput.json" "$OUT/cmdbuf.json" 2>/dev/null
    cp "$dir/trace.json.gz" "$OUT/" 2>/dev/null
    (cd "$dir" && tar czf "$OUT/logs.tgz" --exclude=checkpoints --exclude=tb *.log machine.txt \
      progress targets/*.json brax/*.json cmdbuf/*.json solver td3 2>/dev/null)
    tail -3 "$dir"/*.log;;
esac
