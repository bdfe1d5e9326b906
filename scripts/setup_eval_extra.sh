#!/usr/bin/env bash
# Add the evaluation extra to .venv: swap opencv-python-headless for opencv-contrib-python-headless
# (same version, a superset), so compare_trackers can run OpenCV's CSRT and KCF.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup_env.sh"
PY="$ROOT/.venv/bin/python"
if "$PY" -m pip show -q opencv-contrib-python-headless 2>/dev/null; then
  echo "==> [eval extra] opencv-contrib-python-headless already installed"
  exit 0
fi
echo "==> [eval extra] replacing opencv-python-headless with opencv-contrib-python-headless"
"$PY" -m pip uninstall -y -q opencv-python-headless
"$PY" -m pip install --disable-pip-version-check -q -r "$ROOT/requirements/eval.txt" \
  2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
"$PY" -c "import cv2; cv2.TrackerCSRT_create(); cv2.TrackerKCF_create(); print('==> [eval extra] ready: OpenCV', cv2.__version__, 'with CSRT and KCF')"
