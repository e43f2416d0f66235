#!/usr/bin/env bash
# Builds every crate in release, the FMU libraries once more whole-program optimized
# (profile fmu), and writes every .fmu into target/fmus.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --locked
libraries=()
for crate in fmu/cdylib/* plants/cdylib/*; do
  libraries+=(-p "$(basename "$crate")")
done
cargo build --profile fmu --locked "${libraries[@]}"
target/release/quell --quiet package --binaries target/fmu --out target/fmus
