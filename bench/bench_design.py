"""Wall time of the LMI design (issue 2): design_gains for 1, 4, 8 sectors, Lemma 2 and 3.

Target: 4 sectors well under a second. Prints the median over repetitions, with and
without the sector certificates; the first call (which compiles the cvxpy problems) is
printed in brackets. No assertions: timing never goes in a test.

BLAS threads are pinned to 1 unless OPENBLAS_NUM_THREADS is set: the design works on tiny
matrices, and on a shared 2-core machine OpenBLAS threading made Lemma 3 3-6x slower and
erratic (0.5 s -> 1.5..6 s for 4 sectors).
Run: python bench/bench_design.py [reps]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from ilc.design import design_gains  # noqa: E402


def _time(n: int, lemma: int, certify: bool, reps: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    design_gains(n, lemma=lemma, certify=certify)
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        design_gains(n, lemma=lemma, certify=certify)
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times)


def main(reps: int = 5) -> None:
    threads = os.environ["OPENBLAS_NUM_THREADS"]
    print(f"design_gains wall time, median of {reps} runs (first call in brackets), seconds;")
    print(f"OPENBLAS_NUM_THREADS={threads}")
    print(f"{'sectors':>7} {'lemma':>5} {'design only':>18} {'with certificates':>20}")
    for lemma in (2, 3):
        for n in (1, 4, 8):
            f0, m0 = _time(n, lemma, False, reps)
            f1, m1 = _time(n, lemma, True, reps)
            print(f"{n:>7} {lemma:>5} {m0:>9.3f} [{f0:6.3f}] {m1:>11.3f} [{f1:6.3f}]")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
