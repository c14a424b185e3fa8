#!/usr/bin/env bash
# Frame decoders on the MCU: executed guest instructions per input byte of the firmware's UBX and
# RTCM 3 frame decoders (framing, checksums), on clean streams and on adversarial bytes
# (docs/RESULTS.md, hostile streams section). QEMU mps2-an386 (Cortex-M4F) with the
# translation-block counting plugin (bench/qemu_tb_count.c), symbolized by bench/tb_profile.py
# on a firmware built with debug information: the instructions of `shared_model::wire::framing`
# and of the protocols' checksum code, over the bytes of the stream. Inputs: the Nagoya replay's
# rover UBX and base RTCM 3 (clean); 1 MiB of sync + class + id + the longest length every 6
# bytes as the rover stream; the clean rover with 1 MiB of `D3 03 FF` as the base stream (the
# patterns of `dlepvt bench --decoders`). Run from the repository root; needs qemu-system-arm,
# cc, addr2line, python3 (and defmt-print, as the firmware tests).
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cc -shared -fPIC -O2 -o "$WORK/libtbcount.so" bench/qemu_tb_count.c
CARGO_PROFILE_RELEASE_DEBUG=2 cargo build -q -p firmware --release --target thumbv7em-none-eabihf --features board-mps2
ELF=$PWD/${CARGO_TARGET_DIR:-target}/thumbv7em-none-eabihf/release/firmware
$DLEPVT replay data/matrtklib_static_nagoya/scenario.toml --out "$WORK/clean" > /dev/null
# The longest UBX frame the rover decoder takes: its 4096-byte buffer less four 32-byte strides.
python3 - "$WORK" <<'PY'
import os, shutil, sys
work = sys.argv[1]
length = 4096 - 4 * 32 - 8
ubx = bytes([0xB5, 0x62, 0, 0, length & 0xFF, length >> 8]) * (2**20 // 6)
rtcm = bytes([0xD3, 0x03, 0xFF]) * (2**20 // 3)
for name in ["clean-rover", "ubx-attack", "rtcm-attack"]:
    os.makedirs(f"{work}/{name}")
shutil.copy(f"{work}/clean/rover.ubx", f"{work}/clean-rover/rover.ubx")
open(f"{work}/ubx-attack/rover.ubx", "wb").write(ubx)
shutil.copy(f"{work}/clean/rover.ubx", f"{work}/rtcm-attack/rover.ubx")
open(f"{work}/rtcm-attack/base.rtcm", "wb").write(rtcm)
PY
# framing DIR: the instructions of the frame decoders (framing and checksums) in a run over DIR.
framing() {
  (cd "$1" && qemu-system-arm -machine mps2-an386 -icount shift=0 -nographic \
      -semihosting-config enable=on,target=native -kernel "$ELF" \
      -plugin "$WORK/libtbcount.so,out=$1/counts.txt" > /dev/null)
  MATCH='wire::framing|wire::ubx::fletcher|wire::rtcm::(crc24q|times_mod|times_x)' python3 bench/tb_profile.py "$1/counts.txt" "$ELF" 1
}
row() {
  awk -v n="$1" -v b="$2" -v i="$3" 'BEGIN {printf "| %s | %d | %d | %.1f | %.2f MB/s |\n", n, b, i, i / b, 168 / (i / b)}'
}
# The rover's decoding is the same with or without a base stream: a run's RTCM share is its
# total less the rover-only run's.
rover_only=$(framing "$WORK/clean-rover")
with_base=$(framing "$WORK/clean")
ubx_attack=$(framing "$WORK/ubx-attack")
rtcm_attack=$(framing "$WORK/rtcm-attack")
size() { stat -c %s "$1"; }
echo "| decoder input | bytes | decoder instructions | per byte | at 168 MHz, 1 instruction a cycle |"
echo "|---|---:|---:|---:|---:|"
row "UBX, replayed Nagoya rover stream" "$(size "$WORK/clean/rover.ubx")" "$rover_only"
row "UBX, adversarial (sync + the longest length every 6 bytes)" "$(size "$WORK/ubx-attack/rover.ubx")" "$ubx_attack"
row "RTCM 3, replayed Nagoya base stream (MSM7)" "$(size "$WORK/clean/base.rtcm")" "$((with_base - rover_only))"
row "RTCM 3, adversarial (D3 03 FF repeated)" "$(size "$WORK/rtcm-attack/base.rtcm")" "$((rtcm_attack - rover_only))"
