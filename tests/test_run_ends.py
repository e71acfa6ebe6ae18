"""A run whose law cannot go on ends well defined (issue 28, "Learning runs that end badly
defined"): a JetracerError from the law after trial k (a lag fit it cannot make) ends the
run "failed" with the error as its reason and trials 1..k kept in a complete run
directory, as a diverged or killed run is kept (docs/reliability.md), not a partial one."""

from __future__ import annotations

import dataclasses

from ilc.errors import JetracerError
from sim.run.rundir import load_summary, load_trials
from sim.run.runner import execute, prepare
from sim.scenario import config


@dataclasses.dataclass(frozen=True)
class _FailsAfter:
    """The scenario's law, raising as its fit would from trial `k` on."""

    law: object
    k: int
    seen: list = dataclasses.field(default_factory=list)

    def __getattr__(self, name):
        return getattr(self.law, name)

    def controller(self, prev, reference):
        self.seen.append(1)
        if len(self.seen) >= self.k:
            raise JetracerError("identification needs at least 8 finite samples, got 3")
        return self.law.controller(prev, reference)


def test_a_law_error_after_trial_2_ends_the_run_failed_with_trials_kept(tmp_path):
    prep = prepare(config.load("ellipse", {"ilc.trials": 5, "reference.duration": 2.0}))
    prep = dataclasses.replace(prep, law=_FailsAfter(prep.law, 2))
    out = tmp_path / "run"
    summary = execute(prep, out, recording=False, figures=False)
    assert summary["status"] == "failed"
    assert summary["status_reason"] == (
        "stopped after trial 2: identification needs at least 8 finite samples, got 3"
    )
    assert [m["trial"] for m in summary["trials"]] == [1, 2]
    assert load_summary(out)["status"] == "failed"  # the file, not only the return value
    assert load_trials(out)["state"].shape[0] == 2
