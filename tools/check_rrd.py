#!/usr/bin/env python3
"""Checks a sonofrag .rrd recording with the Rerun command-line tool, as a user would.

`rerun rrd verify FILE` must pass, and `rerun rrd print -vv FILE` must list the expected
entities (particles, broken beams, plate, energy, count and plate time series) and the
`sim_time` timeline.

    pip install rerun-sdk==0.36.3
    python tools/check_rrd.py RUN.rrd [--entity /path ...]

Exit status 0 when every check passes. The `rerun` executable is looked up next to this
Python (a virtual environment's bin/), then on PATH.
"""
import argparse
import os
import shutil
import subprocess
import sys

EXPECTED = [
    "/world/particles",
    "/world/broken_beams",
    "/world/plate",
    "/energy/kinetic_translational_j",
    "/energy/beam_elastic_j",
    "/energy/balance_j",
    "/counts/broken_beams",
    "/counts/fragments",
    "/target/plate_force_n",
    "/damage/azimuthal_correlation_g",
]


def rerun_exe():
    here = os.path.join(os.path.dirname(sys.executable), "rerun")
    if os.path.exists(here):
        return here
    found = shutil.which("rerun")
    if not found:
        sys.exit("rerun not found: pip install rerun-sdk==0.36.3")
    return found


def run(args):
    p = subprocess.run(args, capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        sys.exit(f"{' '.join(args)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p.stdout + p.stderr


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd")
    ap.add_argument("--entity", action="append", default=[], help="another entity that must be present")
    a = ap.parse_args()
    exe = rerun_exe()
    version = run([exe, "--version"]).strip().splitlines()[0].split(" (")[0]
    run([exe, "rrd", "verify", a.rrd])
    text = run([exe, "rrd", "print", "-vv", a.rrd])  # -vv: chunk headers, which name the timelines
    missing = [e for e in EXPECTED + a.entity if e not in text]
    assert not missing, f"entities missing from `rerun rrd print`: {missing}\n{text[:4000]}"
    assert "index_name: sim_time" in text, "no sim_time timeline"
    archetypes = [n for n in ["Points3D", "LineStrips3D", "Boxes3D", "Scalars", "BarChart"] if n in text]
    assert len(archetypes) == 5, f"archetypes found: {archetypes}"
    print(f"{a.rrd}: ok ({version}): rrd verify passed; rrd print lists {len(EXPECTED + a.entity)} expected "
          f"entities on the sim_time timeline, archetypes {archetypes}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
