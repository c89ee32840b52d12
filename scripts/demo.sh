#!/usr/bin/env bash
# The main job on a bundled panorama: split it into six cube faces and merge them back, render a
# synthetic room with exact ground truth, and score depth against it. Outputs in out/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/setup.sh
cargo build --locked --release --bin rpg360
rpg360=target/release/rpg360
out=out/demo
mkdir -p "$out"

pano=tests/assets/panoramas/da2_a0.png
"$rpg360" split --image "$pano" --out "$out/faces"
"$rpg360" merge --faces "$out/faces" --out "$out/merged.png"
"$rpg360" synth --seed 1 --width 1024 --out "$out/room1"
"$rpg360" eval --pred "$out/room1/depth16.png" --gt "$out/room1/depth.npy" | tee "$out/room1/eval.json"
echo "outputs in $out/: faces/face_0..5.png, merged.png, room1/{rgb.png,depth.npy,depth16.png,normals.npy,eval.json}"
