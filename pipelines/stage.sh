#!/usr/bin/env bash
# stage.sh LOG NAME COMMAND...: runs one pipeline stage, appends {"stage", "seconds", "peak_mib",
# "command"} to the JSON-lines file LOG, and fails as the command fails. peak_mib is the stage's
# peak resident memory (GNU time's %M), null where /usr/bin/time is missing. log.json of a config is
# made from LOG.
set -euo pipefail
log=$1; name=$2; shift 2
start=$(date +%s.%N)
peak=null
if [ -x /usr/bin/time ]; then
  memory=$(mktemp)
  trap 'rm -f "$memory"' EXIT
  /usr/bin/time -f '%M' -o "$memory" "$@"
  peak=$(awk 'END { printf "%.1f", $1 / 1024 }' "$memory")
else
  "$@"
fi
end=$(date +%s.%N)
seconds=$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.3f", b - a }')
command=$(printf '%s ' "$@" | sed 's/\\/\\\\/g; s/"/\\"/g; s/ $//')
printf '{"stage": "%s", "seconds": %s, "peak_mib": %s, "command": "%s"}\n' "$name" "$seconds" "$peak" "$command" >> "$log"
