#!/usr/bin/env bash
# Editable pip installs skip data_files: register each package in the venv's ament index and link
# its share folder to the source tree, as `colcon build --symlink-install` would.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
index="$root/.venv/share/ament_index/resource_index/packages"
mkdir -p "$index"
for src in "$@"; do
  name="$(sed -n 's:.*<name>\(.*\)</name>.*:\1:p' "$root/$src/package.xml" | head -1)"
  touch "$index/$name"
  ln -sfn "$root/$src" "$root/.venv/share/$name"
done
