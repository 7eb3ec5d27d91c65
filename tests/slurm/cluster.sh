# shellcheck shell=bash
# cluster.sh - bash library (source it) that runs a throwaway single-node Slurm
# cluster (munged + slurmctld + slurmd as root, everything inside one DIR) for
# integration tests.  Safe under `set -euo pipefail`.
#
#   slurm_install               install slurm + munge via apt if missing (rc 3: cannot, skip;
#                               other rc!=0: the install failed)
#   slurm_start DIR             start munged/slurmctld/slurmd, export SLURM_CONF, wait idle
#   slurm_stop DIR              kill everything started for DIR (EXIT-trap safe)
#   slurm_wait_job JOBID SECS   wait until no task of JOBID is in squeue (rc!=0: timeout)

_slurm_have_all() {
    local c
    for c in sbatch squeue scancel scontrol sinfo slurmctld slurmd munged; do
        command -v "$c" >/dev/null 2>&1 || PATH="$PATH:/usr/sbin:/sbin" command -v "$c" >/dev/null 2>&1 || return 1
    done
}

slurm_install() {
    export PATH="$PATH:/usr/sbin:/sbin"
    _slurm_have_all && return 0
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "slurm_install: apt-get not available, cannot install slurm-wlm and munge" >&2; return 3
    fi
    if [ "$(id -u)" != 0 ]; then
        echo "slurm_install: need root to apt-get install slurm-wlm and munge" >&2; return 3
    fi
    # Keep the packages' init scripts from starting system-wide daemons.
    local policy=/usr/sbin/policy-rc.d made_policy=0 rc=0 out
    if [ ! -e "$policy" ]; then
        printf '#!/bin/sh\nexit 101\n' >"$policy" && chmod 755 "$policy" && made_policy=1
    fi
    # slurm-wlm is only a metapackage over these (sacct is in slurm-client).
    out="$( { apt-get update -qq &&
              DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                  slurmctld slurmd slurm-client munge; } 2>&1 )" || rc=$?
    if [ "$made_policy" = 1 ]; then rm -f "$policy"; fi
    if [ "$rc" != 0 ] || ! _slurm_have_all; then
        echo "$out" >&2; echo "slurm_install: apt-get install failed (rc=$rc)" >&2; return 1
    fi
}

# A TCP port on 127.0.0.1 that nothing listens on (and the next one too).
_slurm_free_port() {
    local p _
    for _ in $(seq 50); do
        p=$((20000 + RANDOM % 30000))
        if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null &&
           ! (exec 3<>"/dev/tcp/127.0.0.1/$((p + 1))") 2>/dev/null; then
            echo "$p"; return 0
        fi
    done
    return 1
}

_slurm_dump_logs() {
    local f
    for f in "$1"/*.log "$1"/*.out; do
        [ -f "$f" ] || continue
        echo "===== $f (last 40 lines) =====" >&2; tail -n 40 "$f" >&2
    done
}

slurm_start() {
    local dir="${1:?usage: slurm_start DIR}"
    export PATH="$PATH:/usr/sbin:/sbin"
    mkdir -p "$dir" && dir="$(cd "$dir" && pwd)"
    # munged wants its socket dir executable by all but writable by no one else.
    chmod 755 "$dir"
    mkdir -p "$dir/state" "$dir/spool" && : >"$dir/pids"
    local host port sock hw
    host="$(hostname -s)"
    port="$(_slurm_free_port)" || { echo "slurm_start: no free port" >&2; return 1; }
    sock="$dir/munge.socket"

    # --- munge: private key (root-owned, 0600), socket/pid/log/seed in DIR
    dd if=/dev/urandom of="$dir/munge.key" bs=1024 count=1 status=none
    chmod 600 "$dir/munge.key"
    SLURM_CLUSTER_SH_DIR="$dir" munged -F --key-file="$dir/munge.key" --socket="$sock" --pid-file="$dir/munged.pid" \
        --log-file="$dir/munged.log" --seed-file="$dir/munged.seed" \
        </dev/null >"$dir/munged.out" 2>&1 &
    echo "$!" >>"$dir/pids"; disown

    # --- slurm.conf; node hardware as slurmd -C reports it (fallback nproc/free)
    hw="$(slurmd -C 2>/dev/null | sed -n 's/^NodeName=[^ ]* //p' | head -n1 || true)"
    [ -n "$hw" ] || hw="CPUs=$(nproc) RealMemory=$(free -m | awk '/^Mem:/{print $2}')"
    cat >"$dir/slurm.conf" <<EOF
ClusterName=test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
CredType=cred/munge
# cred_expire also delays a requeued job's restart (default 120 s)
AuthInfo=socket=$sock,cred_expire=10
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SwitchType=switch/none
MpiDefault=none
JobRequeue=1
ReturnToService=2
KillWait=5
MinJobAge=300
# schedule pending/requeued jobs within ~1 s instead of 30-60 s
SchedulerParameters=sched_interval=1,bf_interval=1
InactiveLimit=0
MailProg=/bin/true
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
NodeName=$host NodeAddr=127.0.0.1 $hw State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
    export SLURM_CONF="$dir/slurm.conf"

    # --- wait for munge's socket before starting slurm
    local _
    for _ in $(seq 50); do
        [ -S "$sock" ] || kill -0 "$(tail -n1 "$dir/pids")" 2>/dev/null || break
        [ -S "$sock" ] && break; sleep 0.1
    done
    if [ ! -S "$sock" ]; then
        echo "slurm_start: munged did not come up" >&2; _slurm_dump_logs "$dir"; return 1
    fi

    # SLURM_CLUSTER_SH_DIR marks the daemons (and slurmstepd, which inherits
    # slurmd's env) so slurm_stop can find strays.  disown: no "Killed" job
    # notices from the caller's shell at stop.  -N: node name even if the
    # hostname does not match.
    SLURM_CLUSTER_SH_DIR="$dir" slurmctld -D -f "$SLURM_CONF" </dev/null >"$dir/slurmctld.out" 2>&1 &
    echo "$!" >>"$dir/pids"; disown
    SLURM_CLUSTER_SH_DIR="$dir" slurmd -D -N "$host" -f "$SLURM_CONF" </dev/null >"$dir/slurmd.out" 2>&1 &
    echo "$!" >>"$dir/pids"; disown

    # --- wait (<= 30 s) for the node to be idle
    # (sinfo retries for minutes when slurmctld is down: bound each call)
    local st="" end=$((SECONDS + 30))
    while [ "$SECONDS" -lt "$end" ]; do
        st="$(timeout 3 sinfo -h -n "$host" -o %T 2>/dev/null || true)"
        [ "$st" = idle ] && return 0
        sleep 0.5
    done
    echo "slurm_start: node '$host' not idle after 30 s (state: '${st}')" >&2
    _slurm_dump_logs "$dir"
    return 1
}

# pids of live processes (other than us) that belong to the cluster in DIR:
# the recorded daemons and slurmstepd (all carry SLURM_CLUSTER_SH_DIR=DIR in
# their env, which also guards against pid reuse) and job processes
# (SLURM_JOB_ID + our SLURM_CONF).
_slurm_cluster_pids() {
    local dir="$1" p s IFS=$'\n'
    local -a e
    for p in $(cat "$dir/pids" 2>/dev/null) /proc/[0-9]*; do
        p="${p#/proc/}"
        [ "$p" = "$$" ] || [ "$p" = "${BASHPID:-}" ] && continue
        mapfile -d '' -t e 2>/dev/null <"/proc/$p/environ" || continue
        s=$'\n'"${e[*]:-}"$'\n'     # env as newline-separated lines, no forks
        if [[ $s == *$'\n'"SLURM_CLUSTER_SH_DIR=$dir"$'\n'* ]] ||
           [[ $s == *$'\n'"SLURM_CONF=$dir/slurm.conf"$'\n'* && $s == *$'\n'SLURM_JOB_ID=* ]]; then
            echo "$p"
        fi
    done
    return 0
}

slurm_stop() {
    local dir="${1:-}" pids _
    [ -n "$dir" ] && [ -d "$dir" ] || return 0
    dir="$(cd "$dir" && pwd)"
    # Cancel jobs while slurmctld is still up (best effort, quick).
    if [ -f "$dir/slurm.conf" ] && kill -0 "$(cat "$dir/slurmctld.pid" 2>/dev/null)" 2>/dev/null; then
        SLURM_CONF="$dir/slurm.conf" timeout 5 scancel --quiet --user=root 2>/dev/null || true
    fi
    pids="$(_slurm_cluster_pids "$dir" | sort -u | tr '\n' ' ')"
    # shellcheck disable=SC2086  # word-split pid list
    if [ -n "${pids// }" ]; then kill -TERM $pids 2>/dev/null || true; fi
    for _ in $(seq 50); do          # up to 5 s for a clean exit
        pids="$(_slurm_cluster_pids "$dir" | sort -u | tr '\n' ' ')"
        [ -z "${pids// }" ] && return 0
        sleep 0.1
    done
    # shellcheck disable=SC2086
    kill -KILL $pids 2>/dev/null || true
    sleep 0.5
    pids="$(_slurm_cluster_pids "$dir" | sort -u | tr '\n' ' ')"
    if [ -n "${pids// }" ]; then
        echo "slurm_stop: still running: $pids" >&2; return 1
    fi
    return 0
}

slurm_wait_job() {
    local id="${1:?usage: slurm_wait_job JOBID TIMEOUT_S}" timeout="${2:?}" out
    local end=$((SECONDS + timeout))
    while [ "$SECONDS" -lt "$end" ]; do
        # -r lists each pending array task on its own line (ID_IDX).
        if out="$(timeout 5 squeue -h -r -o %i 2>/dev/null)"; then
            grep -qE "^${id}(_[0-9]+)?\$" <<<"$out" || return 0
        fi
        sleep 0.5
    done
    echo "slurm_wait_job: job $id still queued after ${timeout}s" >&2
    return 1
}
