#!/usr/bin/env bash
# Frame decoders on the MCU: executed guest instructions per input byte of the firmware's UBX and
# RTCM 3 frame decoders (framing, checksums, the ring's moves), on clean streams and on
# adversarial bytes (docs/RESULTS.md, hostile streams section). QEMU mps2-an386 (Cortex-M4F)
# with the translation-block counting plugin (bench/qemu_tb_count.c), symbolized by
# bench/tb_profile.py on a firmware built with debug information: the instructions of
# `shared_model::wire::framing`, of the protocols' checksum code and of the ring's rotation and
# moves, over the bytes of the stream. Inputs: the Nagoya replay's rover UBX and base RTCM 3
# (clean); the adversarial inputs of `dlepvt bench --decoders` (`--write-attacks`), 1 MiB
# each, UBX as the rover stream, RTCM 3 as the base stream beside the clean rover. Run from the
# repository root; needs qemu-system-arm, cc, addr2line, python3 (and defmt-print, as the
# firmware tests).
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cc -shared -fPIC -O2 -o "$WORK/libtbcount.so" bench/qemu_tb_count.c
CARGO_PROFILE_RELEASE_DEBUG=2 cargo build -q -p firmware --release --target thumbv7em-none-eabihf --features board-mps2
TARGET_DIR=${CARGO_TARGET_DIR:-target}
[[ $TARGET_DIR = /* ]] || TARGET_DIR=$PWD/$TARGET_DIR
ELF=$TARGET_DIR/thumbv7em-none-eabihf/release/firmware
$DLEPVT replay data/matrtklib_static_nagoya/scenario.toml --out "$WORK/clean" > /dev/null
$DLEPVT bench --write-attacks "$WORK/attacks"
mkdir -p "$WORK/clean-rover"
cp "$WORK/clean/rover.ubx" "$WORK/clean-rover/rover.ubx"
# framing DIR: the instructions of the frame decoders in a run over DIR.
framing() {
  (cd "$1" && qemu-system-arm -machine mps2-an386 -icount shift=0 -nographic \
      -semihosting-config enable=on,target=native -kernel "$ELF" \
      -plugin "$WORK/libtbcount.so,out=$1/counts.txt" > /dev/null)
  MATCH='wire::framing|wire::ubx::Ubx|wire::rtcm::(Rtcm3|times|shifted_by_bytes)|core::slice::.*rotate|memmove' \
    python3 bench/tb_profile.py "$1/counts.txt" "$ELF" 1
}
row() {
  awk -v n="$1" -v b="$2" -v i="$3" -v c="$4" 'BEGIN {printf "| %s | %d | %d | %.1f | %s | %.2f MB/s |\n", n, b, i, i / b, c == "" ? "" : sprintf("%.1f %%", 100 * c / (i / b)), 168 / (i / b)}'
}
size() { stat -c %s "$1"; }
# The rover's decoding is the same with or without a base stream: a run's RTCM share is its
# total less the rover-only run's.
rover_only=$(framing "$WORK/clean-rover")
with_base=$(framing "$WORK/clean")
ubx_clean=$(awk -v i="$rover_only" -v b="$(size "$WORK/clean/rover.ubx")" 'BEGIN {print i / b}')
rtcm_clean=$(awk -v i="$((with_base - rover_only))" -v b="$(size "$WORK/clean/base.rtcm")" 'BEGIN {print i / b}')
echo "| decoder input | bytes | decoder instructions | per byte | of clean (per byte) | at 168 MHz, 1 instruction a cycle |"
echo "|---|---:|---:|---:|---:|---:|"
row "UBX, replayed Nagoya rover stream" "$(size "$WORK/clean/rover.ubx")" "$rover_only" ""
row "RTCM 3, replayed Nagoya base stream (MSM7)" "$(size "$WORK/clean/base.rtcm")" "$((with_base - rover_only))" ""
for attack in "$WORK"/attacks/*; do
  dir="$WORK/run-$(basename "$attack")"
  mkdir -p "$dir"
  case "$attack" in
    *.ubx) cp "$attack" "$dir/rover.ubx"; n=$(framing "$dir"); clean=$ubx_clean ;;
    *.rtcm) cp "$WORK/clean/rover.ubx" "$dir/rover.ubx"; cp "$attack" "$dir/base.rtcm"; n=$(($(framing "$dir") - rover_only)); clean=$rtcm_clean ;;
  esac
  row "adversarial: $(basename "$attack")" "$(size "$attack")" "$n" "$clean"
done
