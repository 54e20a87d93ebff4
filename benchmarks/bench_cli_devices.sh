#!/usr/bin/env bash
# Per sample-step cost of `jamshear run` on the CPU with the default devices (one
# one-thread device per core), with --cpu-devices 1, and on JAX's own multi-threaded
# device (README "Cores"). One cycle = wall(2 cycles) - wall(1 cycle), so start-up and
# compilation cancel; per sample-step = that / (n_step * samples).
#
#   bash benchmarks/bench_cli_devices.sh PACKINGS.h5 [SAMPLES=4] [OMEGA=1e-3]
#
# PACKINGS.h5: e.g. `jamshear prepare --n 1000 --phi 0.87 --samples 4 --seed 1 --out pk1000.h5`.
set -euo pipefail
pk=${1:?packing file}; S=${2:-4}; w=${3:-1e-3}
out=$(mktemp -d)
nstep=$(python3 -c "import math; print(math.ceil(2*math.pi/($w*0.05)))")
for cfg in default dev1 threaded; do
  declare -A wall
  for c in 1 2; do
    case $cfg in
      default) pre=(); flag=();;
      dev1) pre=(); flag=(--cpu-devices 1);;
      threaded) pre=(env XLA_FLAGS=--xla_force_host_platform_device_count=1); flag=();;
    esac
    t0=$(date +%s.%N)
    "${pre[@]}" jamshear run "$pk" --gamma0 0.01 --omega "$w" --cycles $c --integrator euler \
      --out "$out/r_${cfg}_$c.h5" --overwrite --quiet "${flag[@]}" > "$out/log_${cfg}_$c.txt" 2>&1
    wall[$c]=$(python3 -c "import time; print(time.time() - $t0)")
  done
  python3 -c "d = ${wall[2]} - ${wall[1]}; print(f'$cfg: {d:.1f} s per cycle, {1e6 * d / ($nstep * $S):.1f} us per sample-step (load {open(\"/proc/loadavg\").read().split()[0]})')"
done
rm -rf "$out"
