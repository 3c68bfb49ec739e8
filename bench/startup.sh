#!/usr/bin/env bash
# Whole-process start-up time: /bin/true, `atc --version`, and the paper's tracking run at 10 Hz
# (verification included, the default), median of N each, interleaved round-robin in one run so
# that the shared machine's load affects every column alike (compare the ratios).
#   bash bench/startup.sh [ATC ...]     (default build/bin/atc; give several binaries, e.g. an
#                                        older build, to compare them in the same run)
#   ATC_STARTUP_N=10                    repetitions (default 10)
# Each process is started with posix_spawn and waited for from one Python process, stdout and
# stderr to /dev/null; the time is spawn to reap.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 0 ] && set -- build/bin/atc
n=${ATC_STARTUP_N:-10}
cfg=experiments/paper_tracking.ini
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
/usr/bin/python3 - "$n" "$cfg" "$dir" "$@" <<'PY'
import os, statistics, sys, time
n, cfg, scratch, atcs = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:]
devnull = os.open(os.devnull, os.O_RDWR)
rows = [("/bin/true", ["/bin/true"])]
for i, atc in enumerate(atcs):
    out = os.path.join(scratch, f"track{i}.h5")
    rows.append((f"{atc} --version", [atc, "--version"]))
    rows.append((f"{atc} run ... rate_hz=10", [atc, "run", "--config", cfg, "--output.rate_hz=10",
                                               "-o", out, "--force"]))
def once(argv):
    t0 = time.perf_counter()
    pid = os.posix_spawn(argv[0], argv, os.environ,
                         file_actions=[(os.POSIX_SPAWN_DUP2, devnull, 1), (os.POSIX_SPAWN_DUP2, devnull, 2)])
    _, status = os.waitpid(pid, 0)
    t = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        sys.exit(f"startup.sh: {' '.join(argv)} exited {code}")
    return t
for _, argv in rows:  # warm the page cache once
    once(argv)
times = {label: [] for label, _ in rows}
for _ in range(n):
    for label, argv in rows:
        times[label].append(once(argv))
base = statistics.median(times["/bin/true"])
print(f"whole-process time, median of {n} (interleaved), ms; ratio to /bin/true")
width = max(len(label) for label, _ in rows)
for label, _ in rows:
    m = statistics.median(times[label])
    print(f"  {label:<{width}}  {1e3 * m:7.2f} ms  {m / base:5.1f}x")
PY
