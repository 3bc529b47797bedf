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
