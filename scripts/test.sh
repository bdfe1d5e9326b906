#!/usr/bin/env bash
# Set up (or update) the environment, then run every test. Extra arguments go to pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup_env.sh"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# Message field type checks on (test/conftest.py sets them too; here they also cover pytest's plugins).
export ROS_PYTHON_CHECK_FIELDS=1
# The 15 slowest tests at the end: where the suite's wall time goes.
exec "$ROOT/.venv/bin/python" -m pytest -p no:cacheprovider --durations=15 test "$@"
