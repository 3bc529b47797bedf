# CPU seconds (utime + stime) from /proc, for the benchmark scripts
# (sourced by scripts/bench_threads.sh and scripts/bench_view.sh).

# CPU seconds of process $1 by thread name, one "name seconds" per line.
threads_cpu() {
    local hz; hz=$(getconf CLK_TCK)
    for t in /proc/"$1"/task/*; do
        n=$(tr ' ' '_' <"$t/comm" 2>/dev/null) || continue
        set -- $(cut -d')' -f2 "$t/stat" 2>/dev/null) || continue
        echo "$n ${12} ${13}"
    done | awk -v hz="$hz" '{a[$1]+=($2+$3)/hz} END {for (k in a) printf "%s %.2f\n", k, a[k]}' | sort
}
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
threads_wait() {
    for t in /proc/"$1"/task/*; do
        n=$(tr ' ' '_' <"$t/comm" 2>/dev/null) || continue
        w=$(cut -d' ' -f2 "$t/schedstat" 2>/dev/null) || continue
        echo "$n $w"
    done | awk '{a[$1]+=$2/1e9} END {for (k in a) printf "%s %.3f\n", k, a[k]}' | sort
}
# CPU seconds of the kernel's ksoftirqd threads so far (softirq work, such
# as loopback network receive, deferred from the thread that caused it).
softirq_cpu() {
    local hz; hz=$(getconf CLK_TCK)
    for p in $(pgrep ksoftirqd); do cut -d')' -f2 "/proc/$p/stat"; done |
        awk -v hz="$hz" '{s += ($12 + $13) / hz} END {printf "%.2f\n", s}'
}
# Minor page faults of the threads of process $1 so far, by thread name
# (field 10 of /proc/PID/task/TID/stat): memory the allocator returned to
# the kernel and took back, each fault under the process's mmap lock.
threads_faults() {
    for t in /proc/"$1"/task/*; do
        n=$(tr ' ' '_' <"$t/comm" 2>/dev/null) || continue
        set -- $(cut -d')' -f2 "$t/stat" 2>/dev/null) || continue
        echo "$n ${8}"
    done | awk '{a[$1]+=$2} END {for (k in a) printf "%s %d\n", k, a[k]}' | sort
}
