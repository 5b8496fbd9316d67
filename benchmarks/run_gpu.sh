#!/usr/bin/env bash
# The measurements behind benchmarks/RESULTS.md's throughput section, one after another on
# one GPU (~25 min on an H100). Usage: bash benchmarks/run_gpu.sh DIR
# DIR/progress says which step is running; each step writes DIR/<step>/*.json and a log.
set -u
out=${1:?usage: bash benchmarks/run_gpu.sh DIR}
mkdir -p "$out"
bench="python3 benchmarks/throughput.py"
step() {
  local name=$1
  shift
  echo "start $name $(date +%T)" >>"$out/progress"
  "$@" --out "$out/$name" >"$out/$name.log" 2>&1
  echo "end $name rc=$? $(date +%T)" >>"$out/progress"
}
step main $bench --part ours --part brax --part update --part stages
step halfcheetah $bench --part halfcheetah
# CUDA graphs for loops and branches too (XLA records fusions and GEMMs by default).
step cmdbuf env XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL \
  $bench --part ours --ours 1x10,16x10 --part update --update-runs 10
# JAX's persistent compilation cache: a second run of the same program.
step cache_cold env JAX_COMPILATION_CACHE_DIR=/tmp/xla_cache $bench --part ours --ours 1x1
step cache_warm env JAX_COMPILATION_CACHE_DIR=/tmp/xla_cache $bench --part ours --ours 1x1
echo done >>"$out/progress"
