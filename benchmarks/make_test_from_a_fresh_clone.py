"""`make test` from a fresh clone, timed: the 5-minute target of `make test` on this project's 2-core machine.

    python benchmarks/make_test_from_a_fresh_clone.py               # clones this checkout's HEAD into a temp dir
    python benchmarks/make_test_from_a_fresh_clone.py --ref main --keep

Clones the commit (nothing installed, no `.venv`), runs `make test` in the clone and prints the wall time in all, the
part spent creating the venv and installing (until `make` writes its `.venv/.installed` stamp), the part spent in
pytest, and the load average before and after: measure with nothing else running. `make bench` does not run it (it
takes minutes and installs everything again).
"""

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 300.0


def load_average() -> str:
    return ", ".join(f"{load:.2f}" for load in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ref", default="HEAD", help="the commit, branch or tag to clone (default: HEAD)")
    parser.add_argument("--keep", action="store_true", help="keep the clone (its make test log: make_test.log)")
    args = parser.parse_args()
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", args.ref], check=True, capture_output=True, text=True
    ).stdout.strip()
    clone = Path(tempfile.mkdtemp(prefix="torchrl_lp_fresh_"))
    try:
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", commit], check=True)
        print(f"commit {commit}, load average before: {load_average()}", flush=True)
        start = time.time()
        with open(clone / "make_test.log", "w") as log:
            code = subprocess.run(["make", "test"], cwd=clone, stdout=log, stderr=subprocess.STDOUT).returncode
        total = time.time() - start
        (stamp,) = (clone / ".venv").glob(".installed*")  # the Makefile's stamp names the TorchRL it installed
        installed = stamp.stat().st_mtime - start
        summary = (clone / "make_test.log").read_text().strip().splitlines()[-1]
        print(f"make test: {'passed' if code == 0 else f'FAILED (exit {code})'}: {summary}")
        minutes, seconds = divmod(round(total), 60)
        print(
            f"in all {total:.0f} s ({minutes} min {seconds:02d} s; target {TARGET_S:.0f} s: "
            f"{'met' if total < TARGET_S else 'missed'}); venv and installs {installed:.0f} s; "
            f"the tests {total - installed:.0f} s"
        )
        print(f"load average after: {load_average()}")
    finally:
        if args.keep:
            print(f"the clone: {clone}")
        else:
            shutil.rmtree(clone, ignore_errors=True)


if __name__ == "__main__":
    main()
