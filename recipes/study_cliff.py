"""The cliff study with the seed-batched tabular engine: ``python recipes/study_cliff.py`` (resumable).

Every row of :func:`torchrl_lp.study.rows.study_rows` at ``--seeds`` seeds, rows of one shape in one batch; each (row,
seed) is written to ``<out>/<row>/seed<k>.json`` and skipped when that file exists, so an interrupted study continues
where it stopped. ``--rows search`` runs :func:`~torchrl_lp.study.rows.search_rows` instead (beyond the issue's list),
``--rows demo`` ``make demo``'s seven rows. ``--figures DIR`` writes the figures of
:func:`~torchrl_lp.study.figures.write_study_figures` and prints the hypothesis table. ``--only`` keeps the rows whose
name contains any of its words; ``--summary`` prints the table of what exists.
"""

import argparse
from pathlib import Path

import torch
from tqdm.auto import tqdm

from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.cliff import cliff_references, run_rows
from torchrl_lp.study.report import cliff_study_page
from torchrl_lp.study.rows import ENGINE_ROW_SETS, row_name
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/runs/cliff")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--budgets", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--sweep-epsilons", type=float, nargs="*", default=[0.05, 0.1])
    parser.add_argument("--only", nargs="*", default=None, help="run only rows whose name contains one of these")
    parser.add_argument(
        "--rows",
        choices=sorted(ENGINE_ROW_SETS),
        default="study",
        help="study: the issue's rows; search: beyond them; demo: make demo's",
    )
    parser.add_argument("--figures", default=None, help="also write the study's figures (per budget) into this folder")
    parser.add_argument("--summary", action="store_true", help="print the table of the existing files and stop")
    parser.add_argument(
        "--readme", default=None, help="also write the tables (and figure links) as markdown to this file"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = ENGINE_ROW_SETS[args.rows](args.budgets, args.sweep_epsilons)
    if args.only:
        rows = [r for r in rows if any(word in row_name(r) for word in args.only)]
    task = make_task("cliff", metric=ExactMatch("observation"))
    mdp = FiniteMDP.from_cliff(task.layout, p_slip=task.p_slip, max_steps=task.max_steps)  # the task each file names
    if not args.summary:
        references = {
            g: cliff_references(task.layout, p_slip=task.p_slip, max_steps=task.max_steps, gamma=g)
            for g in {float(r.gamma) for r in rows}
        }
        for budget in sorted({r.episodes for r in rows}):  # the short rows first: they finish (and are committed) first
            run_rows(
                mdp,
                [r for r in rows if r.episodes == budget],
                range(args.seeds),
                args.out,
                references=references,
                progress=lambda total, desc: tqdm(total=total, desc=desc),
            )
    command = " ".join(
        ["python recipes/study_cliff.py --summary", f"--rows {args.rows}", "--budgets", *map(str, args.budgets)]
        + ([f"--figures {args.figures}"] if args.figures else [])
        + ([f"--readme {args.readme}"] if args.readme else [])
    )
    page = cliff_study_page(
        args.out,
        rows=rows,
        command=command,
        figures_dir=args.figures,
        links_from=Path(args.readme).parent if args.readme else ".",
        mdp=mdp,
        layout=task.layout,
        p_slip=task.p_slip,
    )
    print(page)
    if args.readme:
        Path(args.readme).write_text(page)


if __name__ == "__main__":
    main()
