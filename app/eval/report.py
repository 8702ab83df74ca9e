"""Text forms of evaluation results: the markdown table beside the paper's, and JSON objects."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

from app.eval.runner import CaseResult
from app.eval.table2 import TableRow

NETWORK_NOTE = (
    "Latency and jitter are applied to each direction (as netem on the loopback interface did in the "
    "dissertation: its 20 ms setting gave a 40 ms ping); loss is per datagram per direction."
)


def _settle(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _spread(row: TableRow) -> str:
    if len(row.runs) < 2 or row.yaw_settle_min_s is None or row.yaw_settle_max_s is None:
        return ""
    return f" ({row.yaw_settle_min_s:.2f}–{row.yaw_settle_max_s:.2f})"


def markdown_table(rows: Sequence[TableRow]) -> str:
    seeds = len(rows[0].runs) if rows else 0
    header = (
        "| latency ms | loss % | jitter ms | paper hover | paper yaw s | our hover | our yaw s"
        + (" (median, min–max)" if seeds > 1 else "")
        + " | drift m | alt err m | tilt ° |\n|---:|---:|---:|:---:|---:|:---:|---:|---:|---:|---:|"
    )
    lines = [header]
    for row in rows:
        ours = "Pass" if row.hover_pass else "Fail"
        if seeds > 1:
            ours += f" ({row.hover_passes}/{seeds})"
        lines.append(
            f"| {row.latency_ms:g} | {row.loss_pct:g} | {row.jitter_ms:g} | "
            f"{'Pass' if row.paper_hover_pass else 'Fail'} | {_settle(row.paper_yaw_settle_s)} | {ours} | "
            f"{_settle(row.yaw_settle_s)}{_spread(row)} | {row.max_drift_m:.3f} | "
            f"{row.max_altitude_error_m:.3f} | {row.max_tilt_deg:.1f} |"
        )
    return "\n".join(lines) + "\n"


def result_json(result: CaseResult) -> dict[str, object]:
    data = asdict(result)
    data["network_note"] = NETWORK_NOTE
    return data


def rates_markdown(results: Sequence[CaseResult]) -> str:
    lines = ["| sensor Hz | control Hz | hover | yaw s | drift m | alt err m | tilt ° |",
             "|---:|---:|:---:|---:|---:|---:|---:|"]
    for r in results:
        lines.append(
            f"| {r.sensor_hz:g} | {r.control_hz:g} | {'Pass' if r.hover_pass else 'Fail'} | "
            f"{_settle(r.yaw_settle_s)} | {r.max_drift_m:.3f} | {r.max_altitude_error_m:.3f} | "
            f"{r.max_tilt_deg:.1f} |"
        )
    return "\n".join(lines) + "\n"
