#!/usr/bin/env bash
# The reference suite: the reference controller (with its named deviations), the controller exactly
# as printed, the two ablations and the privileged oracle planner (the ceiling; needs OMPL,
# pip install ".[oracle]"): 100 seeded episodes per scenario (seeds 100000-100099), both robots,
# on the current env id (nav_gym.ENV_ID, e.g. v2). Where results/certified/ holds the suite's
# certificates, every run reports which episodes are solvable and its success among them. Writes
# results/reference_suite/<version>/<robot>/<policy>/
# and, beside each run's files, run.json (env id, git commit, command). Runs already complete
# (a run.json present) are skipped, so an interrupted suite resumes where it stopped.
# Usage: bash scripts/reference_suite.sh [episodes] [workers] [policies...]
#   then: python scripts/suite_table.py results/reference_suite/<version>  (the README's table)
#   The suite is nav_gym.evaluation.suites.REFERENCE_SUITE: its robots, its scenarios, its policies (the
#   default; name some to run only those) and its episodes (the default). SCENARIOS="empty sparse"
#   or ROBOTS=panda in the environment restricts the scenarios or the robots.
set -euo pipefail
usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; }
case "${1:-}" in
  -h|--help) usage; exit 0 ;;
esac
for count in "${1:-1}" "${2:-1}"; do
  [[ "$count" =~ ^[1-9][0-9]*$ ]] || { echo "reference_suite.sh: episodes and workers must be integers >= 1, got '$count' (--help)" >&2; exit 2; }
done
python=${PYTHON:-python}
suite() { "$python" -c "from nav_gym.evaluation.suites import REFERENCE_SUITE, setting; s = REFERENCE_SUITE; $1"; }
episodes="${1:-$(suite 'print(s.episodes)')}"
workers="${2:-1}"
shift $(( $# > 2 ? 2 : $# ))
policies=("$@")
[ ${#policies[@]} -eq 0 ] && read -r -a policies <<< "$(suite 'print(*s.policies)')"
read -r -a robots <<< "${ROBOTS:-$(suite 'print(*s.robots)')}"
suite_scenarios=$(suite 'assert all(not setting(n)[1] for n in s.settings), "settings with fields need --env"; print(*(setting(n)[0] for n in s.settings))')
env_id=$("$python" -c "import nav_gym; print(nav_gym.ENV_ID)")
version="${env_id##*-}"
commit=$(git rev-parse HEAD 2>/dev/null || echo unknown)
dirty=$(git status --porcelain --untracked-files=no 2>/dev/null | grep -q . && echo true || echo false)
for policy in "${policies[@]}"; do
  for robot in "${robots[@]}"; do
    out="results/reference_suite/${version}/${robot}/${policy}"
    [ -f "$out/run.json" ] && { echo "skip $out (done)"; continue; }
    video=(--no-video)
    [ "$policy" = reference ] && video=()
    command=(nav-gym evaluate --policy "$policy" --robot "$robot" --scenario ${SCENARIOS:-$suite_scenarios} --episodes "$episodes"
             --workers "$workers" --out "$out" --quiet "${video[@]}")
    "${command[@]}"
    "$python" - "$out" "$env_id" "$commit" "$dirty" "${command[*]}" <<'EOF'
import json, os, sys
out, env_id, commit, dirty, command = sys.argv[1:]
record = {"env_id": env_id, "git_commit": commit, "working_tree_dirty": dirty == "true", "command": command}
tmp = os.path.join(out, "run.json.tmp")
with open(tmp, "w") as f:
    json.dump(record, f, indent=2)
os.replace(tmp, os.path.join(out, "run.json"))
EOF
  done
done
