#!/usr/bin/env bash
# Real time on the serial build (docs/RESULTS.md, serial ports section): executed guest
# instructions per epoch of the `--features serial` firmware on QEMU's netduinoplus2
# (`-icount shift=0`, the translation-block counting plugin bench/qemu_tb_count.c, symbolized by
# bench/tb_profile.py on a build with debug information), the whole run and the USART
# reception interrupt apart, while bench/serial_receiver.py plays an F9 (it acknowledges the
# configuration) and streams the replayed Nagoya rover stream (undifferenced, all 301 epochs)
# into USART1. Prints the instructions per epoch, per received byte in the interrupt, and the
# epoch's time at 168 MHz and one instruction a cycle. Run from the repository root; needs
# qemu-system-arm, cc, addr2line, python3.
set -euo pipefail
DLEPVT=${DLEPVT:-"cargo run --release -q -p tools --bin dlepvt --"}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cc -shared -fPIC -O2 -o "$WORK/libtbcount.so" bench/qemu_tb_count.c
CARGO_PROFILE_RELEASE_DEBUG=2 cargo build -q -p firmware --release --target thumbv7em-none-eabihf --features serial
TARGET_DIR=${CARGO_TARGET_DIR:-target}
[[ $TARGET_DIR = /* ]] || TARGET_DIR=$PWD/$TARGET_DIR
ELF=$TARGET_DIR/thumbv7em-none-eabihf/release/firmware
cp "$ELF" "$WORK/firmware"
$DLEPVT replay --ud data/matrtklib_static_nagoya/scenario.toml --out "$WORK/replay" > /dev/null
cd "$WORK"
qemu-system-arm -machine netduinoplus2 -display none -monitor none -icount shift=0 \
    -semihosting-config enable=on,target=native -kernel "$WORK/firmware" \
    -serial "unix:$WORK/rover.sock,server=on,wait=on" -serial null -serial "unix:$WORK/out.sock,server=on,wait=on" \
    -plugin "$WORK/libtbcount.so,out=$WORK/counts.txt" > /dev/null 2> "$WORK/qemu.log" &
QEMU=$!
cd - > /dev/null
epochs=$(python3 bench/serial_receiver.py "$WORK/rover.sock" "$WORK/out.sock" "$WORK/replay/rover.ubx")
kill -TERM "$QEMU" 2> /dev/null || true
wait "$QEMU" 2> /dev/null || true
bytes=$(stat -c %s "$WORK/replay/rover.ubx")
total=$(MATCH='.' python3 bench/tb_profile.py "$WORK/counts.txt" "$WORK/firmware" 1)
isr=$(MATCH='serial::on_interrupt|DefaultHandler' python3 bench/tb_profile.py "$WORK/counts.txt" "$WORK/firmware" 1)
awk -v t="$total" -v i="$isr" -v e="$epochs" -v b="$bytes" 'BEGIN {
  printf "| epochs | rover bytes | instructions per epoch | of them the USART interrupt | interrupt per byte | epoch at 168 MHz, 1 instruction a cycle |\n"
  printf "|---:|---:|---:|---:|---:|---:|\n"
  printf "| %d | %d | %.1f M | %.3f M | %.1f | %.0f ms |\n", e, b, t / e / 1e6, i / e / 1e6, i / b, t / e / 168e3
}'
