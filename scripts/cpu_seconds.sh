# CPU seconds (utime + stime) from /proc, for the benchmark scripts
# (sourced by scripts/bench_threads.sh and scripts/bench_view.sh).

# One "name value" line per thread of process $1: its name and what the
# function $2 prints for the thread's /proc directory (threads that end
# meanwhile are skipped).
per_thread() {
    local t n v
    for t in /proc/"$1"/task/*; do
        n=$(tr ' ' '_' <"$t/comm" 2>/dev/null) || continue
        v=$("$2" "$t" 2>/dev/null) || continue
        [[ -n "$v" ]] && echo "$n $v"
    done
}
# Sums per_thread's values by thread name, divided by $1, printed with
# the printf format $2, sorted by name.
sum_by_name() {
    awk -v d="$1" -v f="$2" '{a[$1] += $2 / d} END {for (k in a) printf "%s " f "\n", k, a[k]}' | sort
}
task_ticks() { cut -d')' -f2 "$1/stat" | awk '{print $12 + $13}'; }
task_wait_ns() { cut -d' ' -f2 "$1/schedstat"; }
# CPU seconds of process $1 by thread name, one "name seconds" per line.
threads_cpu() { per_thread "$1" task_ticks | sum_by_name "$(getconf CLK_TCK)" %.2f; }
# CPU seconds of process $1 (all its threads), 0 when there is none.
proc_cpu() {
    [[ -n "$1" && -r /proc/$1/stat ]] || { echo 0; return; }
    cut -d')' -f2 "/proc/$1/stat" | awk -v hz="$(getconf CLK_TCK)" '{printf "%.2f\n", ($12+$13)/hz}'
}
# The machine's CPU time so far, "busy steal total" in clock ticks (from
# /proc/stat): steal is time the hypervisor gave this machine's vCPUs to
# others, a cause of run-to-run spread that no process here can see.
machine_ticks() {
    awk '/^cpu / {busy = $2 + $3 + $4 + $7 + $8; steal = $9; total = 0; for (i = 2; i <= 9; i++) total += $i; print busy, steal, total}' /proc/stat
}
# Seconds the threads of process $1 spent runnable but waiting for a core
# (the run-queue delay, field 2 of /proc/PID/task/TID/schedstat), by thread
# name, one "name seconds" per line: how long the fitter's threads were kept
# from a core, by anything (viewers included, whatever their priority).
threads_wait() { per_thread "$1" task_wait_ns | sum_by_name 1e9 %.3f; }
# CPU seconds of the kernel's ksoftirqd threads so far (softirq work, such
# as loopback network receive, deferred from the thread that caused it).
softirq_cpu() {
    local p
    for p in $(pgrep ksoftirqd); do proc_cpu "$p"; done | awk '{s += $1} END {printf "%.2f\n", s}'
}
