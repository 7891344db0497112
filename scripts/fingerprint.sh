#!/usr/bin/env bash
# Prints a fingerprint of what a gmlg binary computes: one line per output, `name hash`.
# Two binaries that print the same lines compute the same physics, bit for bit: the gas state
# hashes (periodic and closed, AVX-512 and scalar, 1 and 2 threads), an L = 48 pile's
# grains.csv (active region and full updates), a silo's slope.csv and angle numbers, and the
# numbers of a `reproduce --quick` report (its merged sweep files and every number of its
# verdicts and analysis; prose and timings left out).
#
#   scripts/fingerprint.sh target/release/gmlg > after.txt
#   git worktree add /tmp/base REV && (cd /tmp/base && cargo build --release)
#   scripts/fingerprint.sh /tmp/base/target/release/gmlg > before.txt && diff before.txt after.txt
#
# Takes about a minute on a 2-core machine. Extra arguments (e.g. `--rules DIR`) are passed
# to every simulation.
set -euo pipefail
bin=$(realpath "${1:?usage: scripts/fingerprint.sh GMLG_BINARY [--rules DIR]}")
shift
extra=("$@")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

hash_of() { md5sum "$1" | cut -c1-32; }
state_hash() {
    "$bin" gas "$@" "${extra[@]}" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["state_hash"])'
}

for box in --periodic --closed; do
    for simd in "" --no-simd; do
        for t in 1 2; do
            h=$(state_hash --width 256 --height 192 --steps 300 --seed 7 --pg 0.1 --pmu 0.5 \
                --rest-density 0.1 $box $simd --threads $t)
            echo "gas ${box}${simd:+ $simd} threads=$t $h"
        done
    done
done

for mode in "" --full-updates; do
    d="$work/pile$mode"
    "$bin" pile --size 48 --grains 1500 --warmup 6000 --pmu 0.34 --seed 3 --quiet \
        "${extra[@]}" $mode --out "$d" > /dev/null
    echo "pile L=48${mode:+ $mode} grains.csv $(hash_of "$d/grains.csv")"
done

d="$work/silo"
"$bin" silo --width 20 --grains 1500 --extra-rows 40 --pmu 0.5 --seed 2 --quiet \
    "${extra[@]}" --out "$d" > /dev/null
echo "silo slope.csv $(hash_of "$d/slope.csv")"
python3 - "$d/angle.json" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1]))
nums = {k: v for k, v in d.items() if isinstance(v, (int, float)) and "seconds" not in k}
print("silo angle.json numbers", json.dumps(nums, sort_keys=True))
EOF

d="$work/rq"
"$bin" reproduce --quick --out "$d" "${extra[@]}" > /dev/null 2>&1
for f in $(cd "$d/sweeps" && find . -path '*merged*' -name '*.csv' | sort); do
    echo "reproduce --quick sweeps/${f#./} $(hash_of "$d/sweeps/$f")"
done
python3 - "$d/verdicts.json" "$d/analysis/analysis.json" <<'EOF'
import json, re, sys
def numbers(x, out):
    if isinstance(x, bool):
        return
    if isinstance(x, (int, float)):
        out.append(repr(x))
    elif isinstance(x, str):
        out.extend(re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", x))
    elif isinstance(x, list):
        for v in x:
            numbers(v, out)
    elif isinstance(x, dict):
        for k in sorted(x):
            if k in ("method", "note", "notes", "paper", "result", "gmlg_version", "inputs", "figures", "lifetime_from"):
                continue
            numbers(x[k], out)
for path in sys.argv[1:]:
    v = json.load(open(path))
    out = []
    if isinstance(v, list):
        for row in v:
            out.append(row.get("id", "?") + ":" + row.get("verdict", "?"))
            numbers(row.get("measured", ""), out)
    else:
        numbers(v, out)
    print("reproduce --quick", path.split("/")[-1], "numbers", " ".join(out))
EOF
