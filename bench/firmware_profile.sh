#!/usr/bin/env bash
# Where the firmware's instructions go: executed guest instructions per epoch by function on
# the real Nagoya replay (docs/RESULTS.md, firmware section). QEMU mps2-an386 with a TCG
# plugin counting instructions per translation block (bench/qemu_tb_count.c, built with cc),
# symbolized with addr2line on a firmware built with debug information (the same code).
# Run from the repository root; needs qemu-system-arm, cc, addr2line, python3.
set -euo pipefail
WORK=$(mktemp -d)
cc -shared -fPIC -O2 -o "$WORK/libtbcount.so" bench/qemu_tb_count.c
CARGO_PROFILE_RELEASE_DEBUG=2 cargo build -q -p firmware --release --target thumbv7em-none-eabihf --features board-mps2
TARGET_DIR=${CARGO_TARGET_DIR:-target}
[[ $TARGET_DIR = /* ]] || TARGET_DIR=$PWD/$TARGET_DIR
ELF=$TARGET_DIR/thumbv7em-none-eabihf/release/firmware
cargo run --release -q -p tools --bin dlepvt -- replay data/matrtklib_static_nagoya/scenario.toml --out "$WORK/nagoya" > /dev/null
(cd "$WORK/nagoya" && qemu-system-arm -machine mps2-an386 -icount shift=0 -nographic \
      -semihosting-config enable=on,target=native -kernel "$ELF" \
      -plugin "$WORK/libtbcount.so,out=$WORK/counts.txt" > /dev/null)
epochs=$(defmt-print -e "$ELF" < "$WORK/nagoya/defmt.bin" | awk '/^epochs/ {print $2}')
python3 bench/tb_profile.py "$WORK/counts.txt" "$ELF" "$epochs" "${TOP:-30}"
rm -rf "$WORK"
