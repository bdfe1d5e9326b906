#!/usr/bin/env bash
# Flake hunt: run the node, launch, console and bridge tests N times, every second run with a busy loop
# pinned to one core, and print per test how many runs failed and the first failure's message.
#
#   scripts/flake_hunt.sh N [pytest args]
#
# Runs 1, 3, 5, ... are idle; runs 2, 4, ... have a busy loop (`taskset -c CPU`, CPU the last core unless
# FLAKE_HUNT_BUSY_CPU names another) that the script starts and ends by its own PID, also on Ctrl-C
# (a kill of the script alone is acted on when the running pytest ends; the loop also ends by itself
# once the script is gone).
# Arguments naming tests (a path under test/ or a node id: `test/x.py::name`) replace the default set;
# other arguments (-k EXPR, -x, ...) go to pytest beside it. Each run's junit XML, output and the summary
# are kept in FLAKE_HUNT_DIR (default: a new folder under /tmp, named at the start and at the end).
# Environment as scripts/test.sh (loopback discovery, field checks); each pytest run picks its own
# ROS_DOMAIN_ID (test/conftest.py). The environment is not set up here: run scripts/setup_env.sh first.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${SIAMTPN_VENV:-$ROOT/.venv}/bin/python"

# The node, launch, console and bridge tests: every test file that starts DDS participants.
DEFAULT_TESTS=(
  test/test_tracker_node.py test/test_tracker_node_field.py test/test_tracker_node_streams.py
  test/test_robust_mode_nodes.py test/test_robust_own_slack_node.py test/test_robust_target_model_node.py
  test/test_robust_tint_node.py
  test/test_node_shutdown.py
  test/test_dds_round_trip.py
  test/test_image_conversion.py test/test_bag_replay_node.py test/test_bag_tools.py
  test/test_ptz_sim_node.py test/test_ptz_sim_recording.py test/test_ptz_controller_node.py
  test/test_ptz_controller_camera_info.py
  test/test_ptz_manual_input.py test/test_ptz_closed_loop.py test/test_ptz_video_loop.py
  test/test_operator_pick.py test/test_demo.py test/test_demo_sequence.py test/test_readme_commands.py
  test/test_operator_console.py test/test_console_manual_control.py
  test/test_mavlink_gimbal_bridge.py test/test_mavlink_serial.py test/test_onvif_ptz_bridge.py
  test/test_bridge_parameters.py
)

usage() { sed -n '2,15p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2; }
[ $# -ge 1 ] || usage
RUNS="$1"; shift
[[ "$RUNS" =~ ^[1-9][0-9]*$ ]] || usage
[ -x "$PY" ] || { echo "flake_hunt: $PY not found: run scripts/setup_env.sh first" >&2; exit 2; }

tests=(); options=()
for arg in "$@"; do
  if [[ "$arg" == test/* || "$arg" == *.py || "$arg" == *.py::* ]]; then tests+=("$arg"); else options+=("$arg"); fi
done
if [ ${#tests[@]} -eq 0 ]; then
  for file in "${DEFAULT_TESTS[@]}"; do [ -f "$ROOT/$file" ] && tests+=("$file"); done
fi

CPUS="$(nproc)"
BUSY_CPU="${FLAKE_HUNT_BUSY_CPU:-$((CPUS - 1))}"
OUT="${FLAKE_HUNT_DIR:-$(mktemp -d /tmp/flake_hunt.XXXXXX)}"
mkdir -p "$OUT"

busy_pid=""
stop_busy_loop() {
  if [ -n "$busy_pid" ]; then
    kill "$busy_pid" 2>/dev/null || true
    wait "$busy_pid" 2>/dev/null || true
    busy_pid=""
  fi
}
# The busy loop ends with the script whatever ends it: a normal end, a failure, Ctrl-C or a kill.
trap stop_busy_loop EXIT
trap 'echo "flake_hunt: interrupted; runs so far in $OUT" >&2; stop_busy_loop; trap - INT; kill -INT $$' INT
trap 'stop_busy_loop; exit 143' TERM

cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_PYTHON_CHECK_FIELDS=1
echo "flake_hunt: $RUNS run(s) of ${#tests[@]} test path(s), busy loop on CPU $BUSY_CPU of $CPUS in even runs;" \
     "results in $OUT"
started=$SECONDS
for run in $(seq 1 "$RUNS"); do
  mode=idle
  if [ $((run % 2)) -eq 0 ]; then
    mode=busy
    # Busy, and gone within a second of the script even if that is killed outright (SIGKILL).
    taskset -c "$BUSY_CPU" bash -c 'while kill -0 "$1" 2>/dev/null; do for _ in {1..200000}; do :; done; done' \
      busy-loop $$ &
    busy_pid=$!
  fi
  begin=$SECONDS
  set +e
  "$PY" -m pytest -p no:cacheprovider -q -rfE --junitxml="$OUT/run-$run-$mode.xml" "${options[@]}" \
    "${tests[@]}" > "$OUT/run-$run-$mode.log" 2>&1
  rc=$?
  set -e
  stop_busy_loop
  echo "run $run/$RUNS ($mode): exit $rc in $((SECONDS - begin)) s: $(tail -n 1 "$OUT/run-$run-$mode.log")"
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 1 ]; then  # 2 interrupted, 3 internal error, 4 usage, 5 no tests
    echo "flake_hunt: pytest ended with $rc (not a test failure): see $OUT/run-$run-$mode.log" >&2
    break
  fi
done
echo "flake_hunt: $((SECONDS - started)) s in all"
"$PY" "$ROOT/scripts/flake_hunt_summary.py" "$OUT" | tee "$OUT/summary.txt"
