#!/usr/bin/env bash
# Runs make targets on a SLURM cluster (SCHEDULER=slurm, pipelines/scheduler.mk): N targets as one
# job array, then optionally one target as a job that depends on the whole array (afterok), and
# waits for the last job. Every job runs this repository's own make rules with SCHEDULER=local, so
# the work is the same as on one machine; the folder must be on a file system every node sees.
#
#   slurm-array.sh --tasks N --target TEMPLATE [--index-format FMT] [--then TARGET] --logs DIR
#                  [--partition P] [--time T] [--cpus C] [--mem M] [--max-running K] [--options 'FLAGS']
#                  -- MAKE_ARGS...
#
# TEMPLATE holds {i}, replaced by the array index 0..N-1 written with printf's FMT (default %d;
# %02d for part-00). --partition, --time (per job, sbatch --time), --cpus (sbatch
# --cpus-per-task), --mem (per job) go to sbatch as they are; --max-running K runs at most K array
# tasks at once (--array=0-(N-1)%K); --options adds sbatch flags. The Makefile passes its
# SLURM_PARTITION, SLURM_TIME, SLURM_CPUS, SLURM_MEM, SLURM_MAX_RUNNING and SLURM_OPTIONS. Exits
# non-zero, naming the failed tasks and their log files, unless every job completed and every
# target was made.
set -euo pipefail

tasks="" template="" then="" logs="" format="%d"
partition="" time_limit="" cpus="" mem="" max_running="" options=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --tasks) tasks=$2; shift 2 ;;
    --target) template=$2; shift 2 ;;
    --then) then=$2; shift 2 ;;
    --index-format) format=$2; shift 2 ;;
    --partition) partition=$2; shift 2 ;;
    --time) time_limit=$2; shift 2 ;;
    --cpus) cpus=$2; shift 2 ;;
    --mem) mem=$2; shift 2 ;;
    --max-running) max_running=$2; shift 2 ;;
    --options) options=$2; shift 2 ;;
    --logs) logs=$2; shift 2 ;;
    --) shift; break ;;
    *) echo "slurm-array.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
if ! [[ "$tasks" =~ ^[1-9][0-9]*$ ]] || [[ "$template" != *"{i}"* ]] || [[ -z "$logs" ]]; then
  echo "slurm-array.sh: need --tasks N (N >= 1), --target TEMPLATE with {i} and --logs DIR" >&2
  exit 2
fi
command -v sbatch >/dev/null || { echo "SCHEDULER=slurm: sbatch is not on PATH (install SLURM's client, or use SCHEDULER=local)" >&2; exit 1; }

mkdir -p "$logs"
stamp="$logs/.submitted"
touch "$stamp"
# The jobs' make must not inherit this make's jobserver or flags (MAKEFLAGS travels in the
# environment that sbatch exports); their variables are the ones given here.
make_cmd="env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL make --no-print-directory -C $(printf %q "$PWD") SCHEDULER=local"
for a in "$@"; do make_cmd+=" $(printf %q "$a")"; done

flags=(--parsable --chdir "$PWD")
[[ -n "$partition" ]] && flags+=(--partition "$partition")
[[ -n "$time_limit" ]] && flags+=(--time "$time_limit")
[[ -n "$cpus" ]] && flags+=(--cpus-per-task "$cpus")
[[ -n "$mem" ]] && flags+=(--mem "$mem")
# shellcheck disable=SC2206 # --options is a list of flags
[[ -n "$options" ]] && flags+=($options)
range="0-$((tasks - 1))${max_running:+%$max_running}"
task_target=${template//\{i\}/\$(printf $(printf %q "$format") \$SLURM_ARRAY_TASK_ID)}

if [[ -n "$then" ]]; then
  array=$(sbatch "${flags[@]}" --job-name printvol-shards --array "$range" --output "$logs/%A_%a.out" \
    --wrap "$make_cmd $task_target") || { echo "SLURM: sbatch did not accept the job array" >&2; exit 1; }
  echo "submitted job array $array ($tasks tasks: $template), logs in $logs/" >&2
  last=$(sbatch "${flags[@]}" --job-name printvol-merge --wait --dependency "afterok:$array" \
    --kill-on-invalid-dep=yes --output "$logs/%j.out" --wrap "$make_cmd $(printf %q "$then")") || true
  expected=$then
else
  array=$(sbatch "${flags[@]}" --job-name printvol-shards --wait --array "$range" --output "$logs/%A_%a.out" \
    --wrap "$make_cmd $task_target") || true
  last=""
  expected=""
fi

# --parsable prints the job id as soon as the job is accepted: nothing means sbatch refused it (its
# message is above).
if [[ -z "$array" || ( -n "$then" && -z "$last" ) ]]; then
  echo "SLURM: sbatch did not accept the jobs (partition, time, CPUs or memory beyond the cluster's?)" >&2
  exit 1
fi
# sbatch --wait returns 0 for a job cancelled because its dependency failed: check the states.
failed=$(scontrol show job -o "${array%%;*}" 2>/dev/null | grep -v 'JobState=COMPLETED' \
  | sed -n 's/.*ArrayTaskId=\([0-9]*\).*JobState=\([A-Z_]*\).*/task \1: \2/p' || true)
if [[ -n "$failed" ]]; then
  echo "SLURM job array ${array%%;*} failed:" >&2
  echo "$failed" | sed "s|^task \([0-9]*\)|  task \1 (log $logs/${array%%;*}_\1.out)|" >&2
  exit 1
fi
if [[ -n "$expected" ]] && ! [[ "$expected" -nt "$stamp" ]]; then
  echo "SLURM job ${last:-?} did not make $expected (log $logs/${last:-?}.out)" >&2
  exit 1
fi
for i in $(seq 0 $((tasks - 1))); do
  t=${template//\{i\}/$(printf "$format" "$i")}
  if ! [[ -e "$t" ]]; then
    echo "SLURM task $i did not make $t (log $logs/${array%%;*}_$i.out)" >&2
    exit 1
  fi
done
rm -f "$stamp"
