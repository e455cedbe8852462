#!/usr/bin/env bash
# Builds the kit that benches/gpu-run.sh uses on a GPU machine without network access: the
# release binary and the GPU test executables, stripped, under gpu-kit/ (ignored by git; about
# 30 MB). Run it here, then carry gpu-kit/ to the GPU machine with the working tree.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
cargo build --release --example sparse_factor --example device_newton
kit=gpu-kit
rm -rf "$kit"
mkdir -p "$kit/tests"
cp target/release/fibernet target/release/examples/sparse_factor target/release/examples/device_newton "$kit/"
# The test executables of the GPU suites, as cargo names them.
cargo test --release --no-run --message-format=json \
    --test gpu_kernels --test gpu_shaders --test gpu_solve --test gpu_hybrid --test gpu_refill --test gpu_band --test gpu_newton --test gpu_sparse 2>/dev/null |
    python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["target"]["name"], m["executable"])
' | while read -r name exe; do cp "$exe" "$kit/tests/$name"; done
strip "$kit/fibernet" "$kit/sparse_factor" "$kit/device_newton" "$kit"/tests/* 2>/dev/null || true
{ git rev-parse HEAD; git diff --quiet HEAD -- src shaders Cargo.toml || echo "(with uncommitted changes to src, shaders or Cargo.toml)"; } > "$kit/commit.txt"
du -sh "$kit"
ls "$kit" "$kit/tests"
