#!/usr/bin/env bash
# The three throughput benchmarks (statics, dynamics, worst case; issue 12) on whatever device JAX finds,
# each under a timeout, their JSON and logs in one directory, then a summary of the figures.
#
#   benchmarks/gpu.sh [OUTDIR]        OUTDIR: default $OUT (the device runner's folder), else benchmarks/results
#
# Runs unchanged on a CPU and on an accelerator; installs nothing (jax with the accelerator's plugin, equinox,
# optimistix, lineax, diffrax, optax, scipy must be importable: a preflight says what is missing). The
# package is taken from this checkout (PYTHONPATH), so it need not be installed.
#
# Environment:
#   BENCH_MODE      auto (default: full on an accelerator, quick on a CPU) | quick | full
#   BENCH_TIMEOUT   seconds per benchmark (default 300 full, 400 quick: a CPU compiles for minutes)
#   BENCH_ONLY      space-separated subset of "statics dynamics worst_case" (default all three)
#   BENCH_DRY_RUN   1: print the commands, run nothing
#   STATICS_SIZES   full mode: pose counts (default 100000,1000000: one compiled chunk size)
#   STATICS_CAP     full mode: poses per direct_batch call (default: the benchmark's, 1e5 on an accelerator)
#   WORST_SIZES     full mode: pose counts of the worst-case benchmark (default 1000,10000)
#   PYTHON          the interpreter (default python)
# Exit status: 0 when every benchmark ran, else the number that failed or timed out.
set -u
cd "$(dirname "$0")/.."
OUTDIR=${1:-${OUT:-benchmarks/results}}
PY=${PYTHON:-python}
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
mkdir -p "$OUTDIR"

backend=$("$PY" - <<'EOF' 2>"$OUTDIR/preflight.log"
import importlib, sys
missing = []
for name in ("jax", "numpy", "scipy", "equinox", "optimistix", "lineax", "diffrax", "optax", "jaxtyping", "tqdm"):
    try:
        importlib.import_module(name)
    except Exception as e:  # noqa: BLE001
        missing.append(f"{name} ({type(e).__name__}: {e})")
if missing:
    sys.exit("missing: " + "; ".join(missing))
import jax
import cdpr_jax  # noqa: F401  (float64)
print(jax.default_backend())
EOF
)
backend=$(printf '%s\n' "$backend" | tail -n 1)  # the last line: a plugin may print before
if [ -z "$backend" ]; then
    echo "gpu.sh: preflight failed (nothing is installed by this script):" >&2
    tail -n 5 "$OUTDIR/preflight.log" >&2
    exit 99
fi
rm -f "$OUTDIR/preflight.log"

mode=${BENCH_MODE:-auto}
if [ "$mode" = auto ]; then
    if [ "$backend" = cpu ]; then mode=quick; else mode=full; fi
fi
case "$mode" in
quick)
    timeout_s=${BENCH_TIMEOUT:-400}
    statics_args="--quick"
    dynamics_args="--quick --no-progress"
    worst_args="--quick"
    ;;
full)
    timeout_s=${BENCH_TIMEOUT:-300}
    statics_args="--sizes ${STATICS_SIZES:-100000,1000000} --scipy-poses 100 --resident"
    if [ -n "${STATICS_CAP:-}" ]; then statics_args="$statics_args --cap $STATICS_CAP"; fi
    dynamics_args="--no-progress"
    worst_args="--sizes ${WORST_SIZES:-1000,10000} --batch 10000 --vertex-batch 10000"
    worst_args="$worst_args --time-cap $((timeout_s / 2))"
    ;;
*)
    echo "gpu.sh: BENCH_MODE must be auto, quick or full, got '$mode'" >&2
    exit 2
    ;;
esac
echo "gpu.sh: backend $backend, mode $mode, timeout ${timeout_s} s each, results in $OUTDIR"

failed=0
for name in ${BENCH_ONLY:-statics dynamics worst_case}; do
    case "$name" in
    statics) args=$statics_args ;;
    dynamics) args=$dynamics_args ;;
    worst_case) args=$worst_args ;;
    *) echo "gpu.sh: unknown benchmark '$name' in BENCH_ONLY" >&2; exit 2 ;;
    esac
    cmd="timeout --kill-after=15 $timeout_s $PY benchmarks/$name.py $args --json $OUTDIR/$name.json"
    echo "== $name: $cmd"
    if [ "${BENCH_DRY_RUN:-0}" = 1 ]; then continue; fi
    start=$(date +%s)
    $cmd >"$OUTDIR/$name.log" 2>&1
    rc=$?
    tail -n 15 "$OUTDIR/$name.log"
    if [ $rc -eq 124 ] || [ $rc -eq 137 ]; then
        echo "== $name: TIMED OUT after ${timeout_s} s (rc $rc)"
        failed=$((failed + 1))
    elif [ $rc -ne 0 ]; then
        echo "== $name: FAILED (rc $rc; log $OUTDIR/$name.log)"
        failed=$((failed + 1))
    else
        echo "== $name: done in $(($(date +%s) - start)) s"
    fi
done
if [ "${BENCH_DRY_RUN:-0}" = 1 ]; then exit 0; fi

"$PY" -c 'import sys; sys.path.insert(0, "benchmarks"); from _common import summarise; print(summarise(sys.argv[1]))' \
    "$OUTDIR" | tee "$OUTDIR/summary.txt"
exit $failed
