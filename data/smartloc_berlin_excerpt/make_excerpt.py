#!/usr/bin/env python3
"""Cut the shipped smartLoc Berlin excerpt from ../shared/data (run from the repo root):

    python3 data/smartloc_berlin_excerpt/make_excerpt.py ../shared/data/smartloc_berlin_potsdamer_platz

Keeps the RINEX header and the first EPOCHS epochs of the rover file, the navigation records
whose reference time lies within 3 h (GPS) / 1 h (GLONASS) of the excerpt, and the
ground-truth lines of the excerpt's time span, and the `pseudorange3` records (satellite
positions per pseudorange, for the independent orbit check) of the same span. Lines are copied
unchanged.
"""
import pathlib
import sys

EPOCHS = 150
src = pathlib.Path(sys.argv[1])
dst = pathlib.Path(__file__).parent

obs = (src / "Berlin_Potsdamer_Platz.obs").read_text().splitlines(keepends=True)
end_header = next(i for i, l in enumerate(obs) if "END OF HEADER" in l) + 1
out, epochs, i = obs[:end_header], 0, end_header
while i < len(obs) and epochs < EPOCHS:
    line = obs[i]
    nsat = int(line[29:32])
    sat_lines = (nsat + 11) // 12
    out += obs[i:i + sat_lines + nsat]  # 4 types: one line per satellite
    i += sat_lines + nsat
    epochs += 1
(dst / "rover.obs").write_text("".join(out))
span_s = float(obs[i][15:26]) - 41.7 + 60 * (int(obs[i][13:15]) - 10) if i < len(obs) else 1e9

def nav_excerpt(name, lines_per_record, keep_hours):
    lines = (src / name).read_text().splitlines(keepends=True)
    h = next(i for i, l in enumerate(lines) if "END OF HEADER" in l) + 1
    kept = lines[:h]
    for k in range(h, len(lines), lines_per_record):
        rec = lines[k:k + lines_per_record]
        hour = int(rec[0][12:14]) + int(rec[0][15:17]) / 60
        if abs(hour - 11.2) <= keep_hours:
            kept += rec
    (dst / name).write_text("".join(kept))

nav_excerpt("brdc1580.16n", 8, 3.0)
nav_excerpt("brdc1580.16g", 4, 1.0)
gt = (src / "Berlin_Potsdamer_Platz_GT.txt").read_text().splitlines(keepends=True)
(dst / "ground_truth.txt").write_text("".join(l for l in gt if float(l.split()[1]) <= span_s + 0.5))
inp = (src / "Berlin_Potsdamer_Platz_Input.txt").read_text().splitlines(keepends=True)
(dst / "satellites.txt").write_text(
    "".join(l for l in inp if l.startswith("pseudorange3") and float(l.split()[1]) < span_s - 0.05))
