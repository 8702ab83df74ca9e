"""The dissertation's Table 2: its 16 network conditions and its results, beside ours."""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass

from app.eval.runner import CaseOutcome, CaseResult, EvalConfig, NetworkCase, run_cases


@dataclass(frozen=True, slots=True)
class PaperRow:
    case: NetworkCase
    hover_pass: bool
    yaw_settle_s: float | None


def _row(latency: float, loss: float, jitter: float, hover: bool, settle: float | None) -> PaperRow:
    return PaperRow(NetworkCase(latency, loss, jitter), hover, settle)


#: Table 2 of the dissertation (§8.3): latency ms, loss %, jitter ms → hover, 180° yaw settling s.
PAPER_TABLE2: tuple[PaperRow, ...] = (
    _row(0, 0, 0, True, 4.2672),
    _row(20, 0, 0, True, 4.5021),
    _row(100, 0, 0, True, 6.7467),
    _row(800, 0, 0, False, None),
    _row(0, 5, 0, True, 4.1539),
    _row(0, 15, 0, True, 4.3170),
    _row(0, 30, 0, True, 7.2107),
    _row(0, 0, 10, True, 4.3750),
    _row(0, 0, 25, True, 4.6402),
    _row(0, 0, 100, True, 5.9888),
    _row(20, 5, 0, True, 5.7300),
    _row(20, 30, 0, True, 4.3243),
    _row(100, 30, 0, False, None),
    _row(800, 5, 0, False, None),
    _row(20, 0, 10, True, 4.4344),
    _row(100, 0, 100, False, None),
)


@dataclass(frozen=True, slots=True)
class TableRow:
    """One row: our runs of the case (one per seed) summarised, beside the paper's result."""

    latency_ms: float
    loss_pct: float
    jitter_ms: float
    seeds: tuple[int, ...]
    hover_pass: bool
    hover_passes: int
    yaw_settle_s: float | None
    yaw_settle_min_s: float | None
    yaw_settle_max_s: float | None
    max_drift_m: float
    max_altitude_error_m: float
    max_tilt_deg: float
    paper_hover_pass: bool
    paper_yaw_settle_s: float | None
    runs: tuple[CaseResult, ...]

    def as_json(self) -> dict[str, object]:
        data = asdict(self)
        data["runs"] = [asdict(run) for run in self.runs]
        data["seeds"] = list(self.seeds)
        data["seed"] = self.seeds[0]
        return data


def summarise(paper: PaperRow, runs: Sequence[CaseResult]) -> TableRow:
    """Median and spread over seeds; a row passes the hover when the majority of its runs do."""
    settles = [r.yaw_settle_s for r in runs if r.yaw_settle_s is not None]
    passes = sum(r.hover_pass for r in runs)
    majority = passes * 2 > len(runs)
    return TableRow(
        latency_ms=paper.case.latency_ms, loss_pct=paper.case.loss_pct, jitter_ms=paper.case.jitter_ms,
        seeds=tuple(r.seed for r in runs), hover_pass=majority, hover_passes=passes,
        yaw_settle_s=round(statistics.median(settles), 4) if settles and majority else None,
        yaw_settle_min_s=min(settles) if settles else None,
        yaw_settle_max_s=max(settles) if settles else None,
        max_drift_m=statistics.median(r.max_drift_m for r in runs),
        max_altitude_error_m=statistics.median(r.max_altitude_error_m for r in runs),
        max_tilt_deg=statistics.median(r.max_tilt_deg for r in runs),
        paper_hover_pass=paper.hover_pass, paper_yaw_settle_s=paper.yaw_settle_s, runs=tuple(runs),
    )


#: The rows fly in fixed lockstep worlds (whatever the number of jobs), so a result depends only on
#: the seed. The engine's predictor replays every command in flight, so a world costs in
#: proportion to its longest delay: the long-delay rows fly in a world of their own.
LONG_DELAY_MS = 500.0
WORLDS_PER_SEED = 2


@dataclass(frozen=True, slots=True)
class WorldPlan:
    rows: tuple[int, ...]
    world_seed: int
    case_seeds: tuple[int, ...]


def plan_worlds(seed: int, seeds: int) -> list[WorldPlan]:
    plans = []
    long_delay = tuple(i for i, row in enumerate(PAPER_TABLE2) if row.case.latency_ms >= LONG_DELAY_MS)
    short_delay = tuple(i for i in range(len(PAPER_TABLE2)) if i not in long_delay)
    for k in range(seeds):
        for part, rows in enumerate((short_delay, long_delay)):
            world_seed = (seed + k) * WORLDS_PER_SEED + part
            plans.append(WorldPlan(rows, world_seed, tuple((seed + k) * 1000 + i for i in rows)))
    return plans


def _fly_world(plan: WorldPlan, config: EvalConfig) -> list[CaseOutcome]:
    cases = [PAPER_TABLE2[i].case for i in plan.rows]
    return run_cases(cases, plan.case_seeds, config, plan.world_seed)


def run_table2(config: EvalConfig, seed: int, seeds: int, jobs: int = 1,
               progress: Callable[[int, int], None] | None = None,
               ) -> tuple[list[TableRow], list[list[CaseOutcome]]]:
    """All 16 rows, ``seeds`` runs each (seed, seed+1, …), flown in fixed worlds on ``jobs`` processes."""
    plans = plan_worlds(seed, seeds)
    per_row: list[list[CaseOutcome]] = [[] for _ in PAPER_TABLE2]
    report = progress or (lambda done, total: None)
    report(0, len(plans))
    if jobs <= 1:
        results = []
        for done, plan in enumerate(plans, start=1):
            results.append(_fly_world(plan, config))
            report(done, len(plans))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_fly_world, plan, config) for plan in plans]
            for done, _ in enumerate(as_completed(futures), start=1):
                report(done, len(plans))
            results = [future.result() for future in futures]
    for plan, outcomes in zip(plans, results, strict=True):
        for row, outcome in zip(plan.rows, outcomes, strict=True):
            per_row[row].append(outcome)
    pairs = zip(PAPER_TABLE2, per_row, strict=True)
    rows = [summarise(paper, [outcome.result for outcome in outs]) for paper, outs in pairs]
    return rows, per_row
