#!/usr/bin/env bash
# Side-by-side cost per step of sonofrag and LAMMPS BPM on the same scene (issue 7 item 3).
#
#   tools/peer/compare.sh [SCENE] [STEPS] [OUT]
#
# SCENE (default scenes/default.toml) is exported by `sonofrag bench lammps-export` to a LAMMPS
# data file and input (atom_style bpm/sphere, bond_style bpm/rotational, pair_style granular
# Hertz, fix wall/gran plate; src/bench/peer.rs says what differs). Both codes then run the same
# STEPS steps (default 1000) from the same start, on 1 and on 2 cores (rayon threads for
# sonofrag, MPI ranks for LAMMPS, whose BPM styles have no threads), interleaved, and the script
# prints the wall time per step of each and their ratio. LAMMPS comes from PyPI
# (`pip install "lammps[mpi]"`, the 22Jul2025 release with BPM) into tools/peer/.venv if missing.
# SONOFRAG_BIN picks the sonofrag binary (default: the newer of target/release/sonofrag and
# target/quick/sonofrag, so that a stale release build is not timed by mistake).
set -euo pipefail
cd "$(dirname "$0")/../.."
scene=${1:-scenes/default.toml}
steps=${2:-1000}
out=${3:-out/peer}
venv=$(pwd)/tools/peer/.venv
if [ ! -x "$venv/bin/lmp" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "lammps[mpi]"
fi
bin=${SONOFRAG_BIN:-}
if [ -z "$bin" ]; then
  if [ -x target/release/sonofrag ] && { [ ! -x target/quick/sonofrag ] || [ target/release/sonofrag -nt target/quick/sonofrag ]; }; then
    bin=target/release/sonofrag
  else
    bin=target/quick/sonofrag
  fi
fi
echo "sonofrag binary: $bin"
mkdir -p "$out"
"$bin" bench lammps-export --scene "$scene" --steps "$steps" --out "$out/lammps"
# Each prints "wall_ms cpu_ms" per step: wall time, and the CPU time of all its threads or ranks.
# On a shared machine the CPU time is the fairer measure: each code gets a varying share of cores.
lmp_ms() { # ranks; LAMMPS: "Loop time of T on P procs for N steps", "C% CPU use with P MPI tasks"
  (cd "$out/lammps" && "$venv/bin/mpirun" -np "$1" "$venv/bin/lmp" -in in.sonofrag -log "log.np$1" -screen none)
  awk '/^Loop time of/ {w = $4 / $9 * 1e3; p = $6} /CPU use with/ {c = $1 + 0} END {printf "%.3f %.3f", w, w * c / 100 * p}' \
    "$out/lammps/log.np$1"
}
son_ms() { # threads; the same steps from the start (no warm-up)
  "$bin" --threads "$1" bench split --scene "$scene" --steps "$steps" --warm-up 0 --out "$out/sonofrag-t$1" |
    awk '/ms per step$/ {w = $(NF-3)} /^CPU time of all threads per step/ {c = $8} END {printf "%.3f %.3f", w, c}'
}
echo "scene $scene, $steps steps; machine: $(nproc) cores, load average $(cut -d' ' -f1 /proc/loadavg)"
printf "%-6s %14s %14s %8s %16s %16s %8s\n" cores "sonofrag ms" "LAMMPS ms" ratio "sonofrag CPU ms" "LAMMPS CPU ms" "CPU ratio"
for p in 1 2; do
  read -r lw lc <<< "$(lmp_ms "$p")"
  read -r sw sc <<< "$(son_ms "$p")"
  printf "%-6s %14s %14s %8s %16s %16s %8s\n" "$p" "$sw" "$lw" "$(awk -v a="$lw" -v b="$sw" 'BEGIN {printf "%.2f", a / b}')" \
    "$sc" "$lc" "$(awk -v a="$lc" -v b="$sc" 'BEGIN {printf "%.2f", a / b}')"
done
echo "load average at the end $(cut -d' ' -f1 /proc/loadavg)"
