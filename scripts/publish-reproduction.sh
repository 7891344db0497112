#!/usr/bin/env bash
# Publish a finished `gmlg reproduce --full --out DIR` run: copy its report, verdicts, analysis.json
# and figures into docs/reproduce-full/, and replace the V1–V7 table in README.md's "Reproduction"
# section with the report's table, verbatim. The README's prose (command, wall time, what the
# table says) is edited by hand.
#   scripts/publish-reproduction.sh /tmp/rfull
set -euo pipefail
src=${1:?usage: scripts/publish-reproduction.sh REPRODUCE_OUT_DIR}
cd "$(dirname "$0")/.."
dst=docs/reproduce-full
test -f "$src/report.md" || { echo "$src/report.md: missing (not a finished reproduce run)" >&2; exit 2; }
mkdir -p "$dst/analysis"
rm -f "$dst"/analysis/*.png
cp "$src/report.md" "$src/verdicts.json" "$dst/"
cp "$src/analysis/analysis.json" "$src"/analysis/*.png "$dst/analysis/"
# The report's table: from its header row to the last row of the block.
table=$(awk '/^\| # \| result \|/{on=1} on&&!/^\|/{exit} on' "$dst/report.md")
test -n "$table" || { echo "$dst/report.md: no V1–V7 table" >&2; exit 2; }
grep -q '^| # | result |' README.md || { echo "README.md: no V1–V7 table to replace" >&2; exit 2; }
awk -v t="$table" '
  /^\| # \| result \|/ && !done { print t; skip=1; done=1; next }
  skip && /^\|/ { next }
  { skip=0; print }
' README.md > README.md.tmp && mv README.md.tmp README.md
echo "published $src into $dst and README.md's table"
