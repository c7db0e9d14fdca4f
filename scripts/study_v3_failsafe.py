"""The fail-safe stage of the benchmark study v3 (scripts/study_v3.py): the arms, run under the
independent driver on campaigns/failsafe-v3.toml."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark_study import _environment, split
from study_commands import command_line, run

FAILSAFE_CAMPAIGN = Path("campaigns/failsafe-v3.toml")
FAILSAFE_BENCHMARK = "workbench-v3"


@dataclass(frozen=True)
class Arm:
    """One fail-safe study: its name, options beyond the common ones, and which runs (all, or
    the anomalous ones only: the held-out nominal driving is two laps a run)."""

    name: str
    options: tuple[str, ...]
    nominal: bool = False


def failsafe_arms(monitor_share: float | None) -> list[Arm]:
    """The monitor at the paper's 0.999 (every run, the held-out nominal driving included),
    then the references on the anomalous runs: a random trigger that hands over as often as
    the monitor did on failure-free anomalous driving, the condition trigger (the simulator's
    own intensity: it knows the weather, not the failure), the cost curve at 0.99 and 0.9999,
    and the privileged expert fallback. The random arm needs the monitor's share: it is left
    out until the monitor's arm is done."""
    arms = [Arm("monitor-0.999", ("--confidence", "0.999"), nominal=True)]
    if monitor_share is not None:
        share = f"{monitor_share:g}"
        arms.append(Arm(f"random-{share}", ("--trigger", "random", "--handover-share", share)))
    return arms + [
        Arm("condition", ("--trigger", "condition")),
        Arm("monitor-0.99", ("--confidence", "0.99")),
        Arm("monitor-0.9999", ("--confidence", "0.9999")),
        Arm("expert-monitor-0.999", ("--confidence", "0.999", "--fallback", "expert")),
    ]


def failsafe_json(layout: Any, arm: Arm) -> Path:
    return layout.out / "failsafe" / f"{arm.name}.json"


def failsafe_share(layout: Any) -> float | None:
    """The monitor's handover share on failure-free anomalous runs (3 decimals), once known."""
    path = failsafe_json(layout, failsafe_arms(None)[0])
    if not path.exists():
        return None
    summary = json.loads(path.read_text())["summary"]
    return round(float(summary["anomalous_failure_free"]["handover_share"]), 3)


def stage_failsafe(layout: Any, jobs: int) -> None:
    """The arms of :func:`failsafe_arms` one after the other (``handover`` to the lane keeper
    unless the arm says otherwise), sharing one baseline; each arm's runs split over JOBS
    processes, then its JSON from the runs' records. Resumes per arm and per run."""
    from workbench.sim.campaign import load_campaign

    folder = layout.out / "failsafe"
    common = ["study", "failsafe", "--campaign", FAILSAFE_CAMPAIGN, "--driver", layout.driver,
              "--monitor", "deep_ensemble", "--calibration", layout.results("independent"),
              "--calibration-benchmark", FAILSAFE_BENCHMARK, "--baseline", folder / "baseline",
              "--failsafe", "handover", "--quiet"]  # fmt: skip
    names = [r.name for r in load_campaign(FAILSAFE_CAMPAIGN)]
    for index in range(len(failsafe_arms(None)) + 1):  # the random arm appears after the first
        arms = failsafe_arms(failsafe_share(layout))
        if index >= len(arms):
            break
        arm = arms[index]
        if failsafe_json(layout, arm).exists():
            print(f"= {failsafe_json(layout, arm)} exists")
            continue
        runs = names if arm.nominal else [n for n in names if not n.startswith("heldout-")]
        run_arm(layout, arm, [*common, *arm.options, "--out", folder / arm.name], runs, jobs)


def run_arm(layout: Any, arm: Arm, command: list[str | Path], runs: list[str], jobs: int) -> None:
    """The arm's runs side by side, then all of them at once, every run from its record: the
    arm's JSON (written only when that command succeeds)."""
    from workbench.io.atomic import atomic_output

    log = layout.out / "failsafe" / f"{arm.name}.log"
    parts = [only_all(part) for part in split(runs, jobs)]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        list(pool.map(lambda part: run([*command, *part], log), parts))
    with atomic_output(failsafe_json(layout, arm), "w") as out:  # a failure leaves none
        code = subprocess.run(
            command_line([*command, *only_all(runs), "--json"]), env=_environment(), stdout=out,
            check=False,
        ).returncode  # fmt: skip
        if code:
            sys.exit(f"study v3: the fail-safe arm {arm.name} exited with {code}")


def only_all(runs: Sequence[str]) -> list[str]:
    return [a for n in runs for a in ("--only", n)]
