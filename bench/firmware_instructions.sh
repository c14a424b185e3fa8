#!/usr/bin/env bash
# Executed guest instructions per epoch of the firmware, split by engine stage (docs/RESULTS.md,
# firmware section). QEMU mps2-an386 (Cortex-M4F) with -icount shift=0: one instruction is 1 ns
# of virtual time, the 25 MHz SysTick ticks every 40 instructions. The time at 168 MHz assumes
# one instruction per cycle (a lower bound on the STM32F405's time: flash wait states and
# multi-cycle instructions add to it). Also prints the stack high-water mark of each run.
# Run from the repository root; needs qemu-system-arm and defmt-print (`cargo xtask test`
# installs both).
set -euo pipefail
# DLEPVT: the command that runs dlepvt (default: cargo run of the release build).
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
cargo build -q -p firmware --release --target thumbv7em-none-eabihf --features board-mps2
TARGET_DIR=${CARGO_TARGET_DIR:-target}
[[ $TARGET_DIR = /* ]] || TARGET_DIR=$PWD/$TARGET_DIR
ELF=$TARGET_DIR/thumbv7em-none-eabihf/release/firmware
WORK=$(mktemp -d)
$DLEPVT replay data/matrtklib_static_nagoya/scenario.toml --out "$WORK/nagoya" > /dev/null
$DLEPVT replay data/matrtklib_static_nagoya/scenario.toml --ud --out "$WORK/nagoya-ud" > /dev/null
$DLEPVT simulate --preset deep --seed 5 --duration 120 --out "$WORK/sim-scenario" --name sim_deep_4c > /dev/null
$DLEPVT replay "$WORK/sim-scenario/scenario.toml" --out "$WORK/sim" > /dev/null
echo "| scenario | epochs | I/O | baseline | tokens | model | MAPA | total | at 168 MHz | stack |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
for s in nagoya nagoya-ud sim; do
  (cd "$WORK/$s" && qemu-system-arm -machine mps2-an386 -icount shift=0 -nographic \
        -semihosting-config enable=on,target=native -kernel "$ELF" > /dev/null)
  defmt-print -e "$ELF" < "$WORK/$s/defmt.bin" | awk -v name="$s" '
    /^epochs/ {epochs=$2}
    /^stage_ticks/ {io=$3; bl=$5; tk=$7; md=$9; mp=$11}
    /^stack_high_water_bytes/ {stack=$2}
    END {
      f = 40 / epochs / 1e6;  # million instructions per epoch
      total = (io+bl+tk+md+mp) * f;
      printf "| %s | %d | %.2fM | %.2fM | %.2fM | %.2fM | %.2fM | %.1fM | %.0f ms | %d B |\n", name, epochs, io*f, bl*f, tk*f, md*f, mp*f, total, total / 168 * 1000, stack
    }'
done
rm -rf "$WORK"
