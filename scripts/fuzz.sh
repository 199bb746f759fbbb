#!/usr/bin/env bash
# A longer fuzz run than the test suite's: every parser (tests/fuzz.rs) and the CLI's numbers
# (src/cli/fuzz.rs), CASES seeded mutations each (default 200000; the test suite runs 5000 per
# parser and 3000 per CLI command line). Each test prints the cases it tried, accepted and refused.
# FAT_FUZZ_SEED=N starts from another seed; a panic prints the input that caused it.
#
# Usage: scripts/fuzz.sh [CASES]
set -euo pipefail
cd "$(dirname "$0")/.."
cases="${1:-200000}"
case "$cases" in
  '' | *[!0-9]*)
    echo "usage: scripts/fuzz.sh [CASES]   (CASES: a number, default 200000)" >&2
    exit 2
    ;;
esac
export FAT_FUZZ_CASES="$cases"
cargo="${CARGO:-cargo}"
echo "fuzz: $cases cases per parser (FAT_FUZZ_SEED=${FAT_FUZZ_SEED:-1})"
start=$(date +%s)
"$cargo" test --release --test fuzz -- --nocapture
"$cargo" test --release --bin fat cli::fuzz -- --nocapture
echo "fuzz: done in $(($(date +%s) - start)) s"
