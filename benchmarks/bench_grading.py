"""How much the grader costs on top of simply running a notebook.

For the Lab 1 solution notebook, in one run:
  * plain: execute the notebook once with nbclient (a fresh kernel, all cells, the public checks);
  * graded: ``grade_submission`` on the same notebook (sandbox start, fresh kernel, the student's
    cells, then every public and hidden check evaluated case by case and judged here);
  * the batch: ``grade`` over N copies with --workers 2, seconds per submission.

Usage: python benchmarks/bench_grading.py [--copies N] [--no-sandbox]
"""

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coursekit.grading import GradeOptions, grade, grade_submission, sandbox_available  # noqa: E402

LAB = ROOT / "solutions" / "lab1_mdp.ipynb"


def plain_run(path: Path) -> float:
    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=6, help="submissions in the batch")
    parser.add_argument("--no-sandbox", action="store_true")
    args = parser.parse_args(argv)
    options = GradeOptions(timeout=300, sandbox=not args.no_sandbox, seed=0)
    print(f"isolation: {'bubblewrap' if options.sandbox and sandbox_available() is None else 'none'}")

    plain = min(plain_run(LAB) for _ in range(2))
    graded = []
    for _ in range(2):
        start = time.perf_counter()
        record = grade_submission(str(LAB), str(LAB), options)
        graded.append(time.perf_counter() - start)
    assert record["total"] == record["max"], record
    n_checks = sum(len(q["public"]) + q["hidden_total"] for q in record["questions"].values())

    with tempfile.TemporaryDirectory() as tmp:
        subs = Path(tmp) / "subs"
        subs.mkdir()
        for i in range(args.copies):
            shutil.copy(LAB, subs / f"student{i:02d}.ipynb")
        start = time.perf_counter()
        grade(str(LAB), subs, Path(tmp) / "out", workers=2, options=options, progress=False)
        batch = time.perf_counter() - start

    print(f"plain nbclient execution of the notebook:   {plain:6.2f} s")
    print(f"grade_submission (one submission, {n_checks} checks): {min(graded):6.2f} s "
          f"({min(graded) / plain:.2f}x plain)")
    print(f"batch of {args.copies} with 2 workers:            {batch:6.2f} s "
          f"({batch / args.copies:.2f} s per submission)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
