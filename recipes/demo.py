"""``make demo``: the cliff-walk reproduction. QL (gamma 0.6, 0.9, 1.0), QL-LP, MC and MC-LP (gamma 1.0), 5 seeds each,
against the exact optimum; prints the table and writes the figures to ``outputs/demo/``.

    python recipes/demo.py [--seeds 5] [--workers 2] [--out outputs/demo] [hydra overrides ...]
"""

import argparse
import time
from pathlib import Path

from torchrl_lp.training.reproduce import run_cliff_reproduction, write_report

CONFIG_DIR = Path(__file__).resolve().parent / "conf"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="outputs/demo")
    parser.add_argument("overrides", nargs="*", help="hydra overrides applied to every run, e.g. train.episodes=2000")
    args = parser.parse_args()
    started = time.perf_counter()
    results = run_cliff_reproduction(config_dir=CONFIG_DIR, out_dir=args.out, seeds=args.seeds, workers=args.workers, extra_overrides=tuple(args.overrides))
    table, figures = write_report(results, args.out)
    print(table)
    print(f"\n{len(results)} runs in {time.perf_counter() - started:.0f} s; figures: " + ", ".join(str(f) for f in figures))


if __name__ == "__main__":
    main()
