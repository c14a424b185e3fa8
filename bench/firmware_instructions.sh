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
$DLEPVT replay "$WORK/sim-scenario/scenario.toml" --ud --out "$WORK/sim-ud" > /dev/null
echo "| scenario | epochs | I/O | baseline | tokens | model | MAPA | total | at 168 MHz | stack |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
for s in nagoya nagoya-ud sim sim-ud; do
  (cd "$WORK/$s" && qemu-system-arm -machine mps2-an386 -icount shift=0 -nographic \
        -semihosting-config enable=on,target=native -kernel "$ELF" > /dev/null)
  defmt-print -e "$ELF" < "$WORK/$s/defmt.bin" > "$WORK/$s/log.txt"
  awk -v name="$s" '
    /^epochs/ {epochs=$2}
    /^stage_ticks/ {io=$3; bl=$5; tk=$7; md=$9; mp=$11}
    /^stack_high_water_bytes/ {stack=$2}
    END {
      f = 40 / epochs / 1e6;  # million instructions per epoch
      total = (io+bl+tk+md+mp) * f;
      printf "| %s | %d | %.2fM | %.2fM | %.2fM | %.2fM | %.2fM | %.1fM | %.0f ms | %d B |\n", name, epochs, io*f, bl*f, tk*f, md*f, mp*f, total, total / 168 * 1000, stack
    }' "$WORK/$s/log.txt"
done
# The model stage by layer: the integer network's layers in compute order
# (shared_model::learned::inference::integer::LAYERS; the firmware's 4 encoder and 2 decoder
# blocks), M instructions per epoch.
echo
echo "| layer | nagoya | nagoya-ud | sim | sim-ud |"
echo "|---|---:|---:|---:|---:|"
awk -v names="embedding,encoder 1 attention,encoder 1 feed-forward,encoder 2 attention,encoder 2 feed-forward,encoder 3 attention,encoder 3 feed-forward,encoder 4 attention,encoder 4 feed-forward,decoder 1 self-attention,decoder 1 cross-attention,decoder 1 feed-forward,decoder 2 self-attention,decoder 2 cross-attention,decoder 2 feed-forward,head" '
  FNR == 1 {file++}
  /^epochs/ {epochs[file] = $2}
  /^layer_ticks/ {ticks[$2, file] = $3}
  END {
    layers = split(names, name, ",")
    for (i = 0; i < layers; i++) {
      printf "| %s |", name[i + 1]
      for (f = 1; f <= file; f++) printf " %.2fM |", ticks[i, f] * 40 / epochs[f] / 1e6
      printf "\n"
    }
  }' "$WORK/nagoya/log.txt" "$WORK/nagoya-ud/log.txt" "$WORK/sim/log.txt" "$WORK/sim-ud/log.txt"
rm -rf "$WORK"
