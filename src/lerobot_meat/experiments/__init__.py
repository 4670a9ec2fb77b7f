"""The experiment harness: declarative plans of MEAT against ACT, run resumably through LeRobot's real CLIs.

A plan (YAML or JSON) names tasks, seeds, the observation, the scripted dataset, training and evaluation
settings and models; every (task, model, seed) is a run with its own directory, and a run whose
`status.json` says done is never redone, so a plan can be finished across several invocations.

- `plan`: the plan (`Plan`, `Run`), `load_plan` / `parse_plan`; `sections`: its sections' typed specs.
- `decoding`: draccus decoding with strict scalars; `PlanError` names the bad field.
- `commands`: the `lerobot-meat-scripted` / `lerobot-train` / `lerobot-eval` / `lerobot-meat-routing` lines.
- `stages`: `Stage`, the one resumable step (skip when complete, clean a partial output, run, verify), and
  the dataset, train, eval and routing stages of a plan; `CommandRunner`, `subprocess_runner`.
- `store`: the run store (`RunStore`: where every output of a plan goes) and the `status.json` records
  (`RunStatus`, `DatasetStatus`).
- `executors`: `Executor`, the job-level interface, with `Job`, `record_dataset` and `run_job`;
  `LocalExecutor` runs jobs one after another here, under the directory locks of `executors.locks`.
- `execute`: `execute_plan` picks the runs that still need work and hands them to an executor; `dry_run`.
- `aggregate`: Table 1, Table 3 and bootstrap differences as typed records (`Results`).
- `report`: `results.md` / `results.json` from those records.
- `compare`: one model pair's differences across several plans' stores, by the number of tasks pooled.
- `cli`: the `lerobot-meat-experiment` command (`python -m lerobot_meat.experiments`).
"""

from lerobot_meat.experiments.aggregate import Results, aggregate_plan
from lerobot_meat.experiments.execute import dry_run, execute_plan
from lerobot_meat.experiments.executors import Executor, Job, LocalExecutor
from lerobot_meat.experiments.plan import Plan, PlanError, Run, load_plan, parse_plan
from lerobot_meat.experiments.report import write_results

__all__ = [
    "Executor",
    "Job",
    "LocalExecutor",
    "Plan",
    "PlanError",
    "Results",
    "Run",
    "aggregate_plan",
    "dry_run",
    "execute_plan",
    "load_plan",
    "parse_plan",
    "write_results",
]
