#!/usr/bin/env bash
# Side by side: run benchmark scripts of this tree against the package at commit OLD and against
# this tree, one after the other in one session (this tree's .venv; the scripts are this tree's, the
# imported tdoa_env / baselines are OLD's through PYTHONPATH on a temporary git worktree).
#   benchmarks/compare_commits.sh 0280721 benchmarks/bench_env.py
set -euo pipefail
old=${1:?usage: $0 OLD_COMMIT SCRIPT [ARGS...]}
shift
here=$(cd "$(dirname "$0")/.." && pwd)
tree=$(mktemp -d)
trap 'git -C "$here" worktree remove --force "$tree" >/dev/null 2>&1 || rm -rf "$tree"' EXIT
git -C "$here" worktree add --detach --force "$tree" "$old" >/dev/null 2>&1
echo "=== $old ($(git -C "$here" log -1 --format=%s "$old" | cut -c1-60)...)"
(cd "$tree" && PYTHONPATH="$tree" "$here/.venv/bin/python" "$here/$1" "${@:2}")
echo "=== this tree ($(git -C "$here" rev-parse --short HEAD)$(git -C "$here" diff --quiet || echo '+changes'))"
(cd "$here" && "$here/.venv/bin/python" "$here/$1" "${@:2}")
