#!/usr/bin/env bash
# Rebuild constraints.txt from a fresh venv made of requirements.txt alone.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
python3.11 -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q -r "$root/requirements.txt" 2>&1 | grep -v "is ignored" || true
{
  echo "# Every package the venv holds, pinned (pip freeze of a venv built from requirements.txt)."
  echo "# Regenerate: scripts/lock.sh"
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable
} > "$root/constraints.txt"
echo "wrote $root/constraints.txt"
