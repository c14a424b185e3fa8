#!/usr/bin/env python3
"""Counts the UBX frames with a valid checksum in u-blox logs (plain or gzip), by class and id,
as JSON: {"<file>": {"total": n, "02-15": n, ...}}. An independent check of the frame
decoder (`tests/tests/solve_inputs.rs` compares): written from the UBX protocol description
(sync B5 62, class, id, little-endian 16-bit length, payload, 8-bit Fletcher checksum over
class .. payload), not from shared-model's code. After a valid frame the scan goes on behind
it, after an invalid candidate one byte further. (pyubx2 1.4.0 counts the same on the
undamaged logs; on the damaged Galway base its NMEA branch raises a UnicodeDecodeError.)

Usage: scripts/ubx_frame_count.py LOG...
"""
import collections
import gzip
import json
import sys


def frames(data):
    counts = collections.Counter()
    i, n = 0, len(data)
    while True:
        i = data.find(b"\xb5\x62", i)
        if i < 0 or i + 8 > n:
            return counts
        length = data[i + 4] | data[i + 5] << 8
        end = i + 6 + length + 2
        if end <= n:
            a = b = 0
            for x in data[i + 2 : i + 6 + length]:
                a = (a + x) & 0xFF
                b = (b + a) & 0xFF
            if data[end - 2] == a and data[end - 1] == b:
                counts["%02X-%02X" % (data[i + 2], data[i + 3])] += 1
                i = end
                continue
        i += 1


def main(paths):
    out = {}
    for path in paths:
        with open(path, "rb") as f:
            raw = f.read()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        counts = frames(raw)
        out[path] = dict(counts, total=sum(counts.values()))
    json.dump(out, sys.stdout, indent=1, sort_keys=True)
    print()


if __name__ == "__main__":
    main(sys.argv[1:])
