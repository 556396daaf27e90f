"""The paper's exploration claims (issue 38): the double-sided maze's hidden rewards (Fig. 14/18) and the shuffled
maze (Fig. 16), MURAL vs VICE vs SAC-sparse at the headline budget, collected and tabulated.

Runs live outside the work tree as ``$HOME/mural-runs/exploration/<env>/<method>/seed<k>/`` and continue with
``resume=true``:

    python sota-implementations/mural/mural.py env=double_sided_maze baseline=mural seed=0 \\
        collector.total_frames=300000 hydra.run.dir=$HOME/mural-runs/exploration/double_sided_maze/mural/seed0
    python sota-implementations/mural/reproduce/exploration.py --runs $HOME/mural-runs/exploration  # copy, figures
    python sota-implementations/mural/reproduce/exploration.py --report-only     # from the copies alone
    python sota-implementations/mural/reproduce/exploration.py --check-rows 2    # re-run 2 epochs of each copy

It copies ``metrics.jsonl``, ``.hydra/`` and the last picture of every run to
``docs/results/exploration/<env>/<method>/seed<k>/`` (as ``headline.py`` does), plus ``visitation.pt``: a random
tenth of the true positions in its replay buffer, for the visitation pictures (the checkpoint stays behind). Then
it writes ``exploration.csv`` (``headline.py``'s table: last-3 eval success, env steps and minutes to the 80 % bar...)
and, per env with runs, the figures and tables of ``hidden_rewards.py --committed`` and ``shuffled_maze.py --committed``
in the env's folder. ``--check-rows K`` re-runs the first K epochs of each copy from its own overrides and compares
the rows (``headline.check_rows``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import headline
import hidden_rewards
import method_runs as mr
import shuffled_maze

from torchrl_mural.training import latest_checkpoint

OUT = mr.REPO / "docs" / "results" / "exploration"
FIGURES = {"double_sided_maze": hidden_rewards, "shuffled_zigzag_maze": shuffled_maze}


def collect(runs: Path, out: Path) -> list[Path]:
    """:func:`headline.collect`, and each run's visitation subsample where its checkpoint is at hand."""
    copied = headline.collect(runs, out)
    for dest in copied:
        run = runs / dest.relative_to(out)
        if latest_checkpoint(run / "checkpoint") is not None:
            mr.save_visitation(run, dest)
    return copied


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path.home() / "mural-runs" / "exploration")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--report-only", action="store_true", help="tabulate the copies in --out only")
    parser.add_argument("--check-rows", type=int, default=None, metavar="K", help="re-run K epochs of each copy")
    parser.add_argument("--only", default="*", help="with --check-rows: a glob on <env>/<method>/seed<k>")
    args = parser.parse_args(argv)
    if args.check_rows is not None:
        return headline.check_rows(args.out, args.check_rows, only=args.only)
    if not args.report_only:
        collect(args.runs, args.out)
    rows = headline.table(args.out)
    if rows:
        mr.write_rows(rows, args.out / "exploration.csv")
    for env, script in FIGURES.items():  # an env with runs of the figure's methods (not only variants)
        if any((args.out / env / folder).glob("seed*/metrics.jsonl") for folder in script.FOLDERS.values()):
            script.main(["--committed", str(args.out / env)])
    return rows


if __name__ == "__main__":
    main()
