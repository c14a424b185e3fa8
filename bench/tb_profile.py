#!/usr/bin/env python3
"""Instructions per epoch by function from a QEMU translation-block count (qemu_tb_count.c).

Usage: tb_profile.py COUNTS ELF EPOCHS [TOP]. Each block's instructions times executions is
charged to the innermost function of `shared_model`, `firmware`, `libm` or `compiler_builtins`
that addr2line names at the block's start (inlined frames included), so inlined helpers count
to the kernel they were written in. Needs an ELF with debug information. With MATCH=REGEX in
the environment it prints instead the total of the functions whose name matches (one line:
the instructions, not divided by EPOCHS).
"""
import os
import collections
import re
import subprocess
import sys

counts, elf, epochs = sys.argv[1], sys.argv[2], float(sys.argv[3])
top = int(sys.argv[4]) if len(sys.argv) > 4 else 30
executed = collections.Counter()
for line in open(counts):
    start, instructions, executions = line.split()
    executed[int(start, 16)] += int(instructions) * int(executions)
starts = sorted(executed)
lines = subprocess.run(["addr2line", "-e", elf, "-f", "-i", "-C", "-a"] + [hex(a) for a in starts], capture_output=True, text=True, check=True).stdout.splitlines()
frames, current, i = {}, None, 0
while i < len(lines):
    if lines[i].startswith("0x"):
        current = int(lines[i], 16)
        frames[current] = []
        i += 1
    else:
        # `<T as Trait>::f` is T's `f`; other generic arguments are dropped.
        name = re.sub(r"<([\w:]+) as [\w:]+(<.*?>)?>", r"\1", lines[i])
        frames[current].append(re.sub(r"<.*?>", "", name).strip())
        i += 2
ours = re.compile(r"^(shared_model|firmware|libm|compiler_builtins)::|DotI8")
by_function = collections.Counter()
for start, n in executed.items():
    chain = frames.get(start) or ["?"]
    by_function[next((f for f in chain if ours.search(f)), chain[-1])] += n
total = sum(executed.values())
if os.environ.get("MATCH"):
    wanted = re.compile(os.environ["MATCH"])
    print(sum(n for function, n in by_function.items() if wanted.search(function)))
    sys.exit(0)
print(f"{total / epochs / 1e6:.1f} M instructions per epoch")
for function, n in by_function.most_common(top):
    print(f"{n / epochs / 1e6:8.2f} M  {100 * n / total:5.1f} %  {function[:110]}")
