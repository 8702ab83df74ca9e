"""Evaluation plots (matplotlib, PNG, no display): yaw after the step with the ±5° band, the path,
and settling time against latency, loss and jitter beside the dissertation's."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.eval.runner import CaseOutcome
from app.eval.table2 import TableRow


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def case_title(result_latency_ms: float, loss_pct: float, jitter_ms: float) -> str:
    return f"latency {result_latency_ms:g} ms, loss {loss_pct:g} %, jitter {jitter_ms:g} ms"


def plot_case(outcome: CaseOutcome, path: Path) -> None:
    """Yaw against time after the 180° step, with the band; and the horizontal path."""
    plt = _pyplot()
    result, trace = outcome.result, outcome.trace
    fig, (ax_yaw, ax_path) = plt.subplots(1, 2, figsize=(11, 4.2))
    yaw_deg = np.degrees(np.unwrap(trace.yaw_rad))
    if yaw_deg.size:
        yaw_deg -= 360.0 * np.round(yaw_deg[0] / 360.0)
    ax_yaw.plot(trace.yaw_times_s, yaw_deg, color="tab:blue", lw=1.4, label="yaw")
    ax_yaw.axhspan(175.0, 185.0, color="tab:green", alpha=0.2, label="±180° ± 5°")
    ax_yaw.axhspan(-185.0, -175.0, color="tab:green", alpha=0.2)
    if result.yaw_settle_s is not None:
        label = f"settled {result.yaw_settle_s:.2f} s"
        ax_yaw.axvline(result.yaw_settle_s, color="tab:red", ls="--", lw=1, label=label)
    ax_yaw.set_xlabel("time after the yaw step (s)")
    ax_yaw.set_ylabel("yaw (°)")
    ax_yaw.legend(loc="lower right")
    ax_yaw.grid(alpha=0.3)
    x0, _, z0 = trace.setpoint_m
    ax_path.plot(trace.path_m[:, 0] - x0, trace.path_m[:, 1] - z0, lw=1.0, color="tab:purple")
    ax_path.add_patch(plt.Circle((0.0, 0.0), 0.5, fill=False, ls="--", color="tab:green"))
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x − setpoint (m, east)")
    ax_path.set_ylabel("z − setpoint (m, south)")
    ax_path.set_title("path (0.5 m circle: the hover limit)")
    ax_path.grid(alpha=0.3)
    verdict = "hover PASS" if result.hover_pass else "hover FAIL"
    fig.suptitle(f"{case_title(result.latency_ms, result.loss_pct, result.jitter_ms)} — {verdict}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_summary(rows: Sequence[TableRow], path: Path) -> None:
    """Settling time per row, ours beside the dissertation's; a missing bar is a failed hover."""
    plt = _pyplot()
    labels = [f"{r.latency_ms:g}/{r.loss_pct:g}/{r.jitter_ms:g}" for r in rows]
    ours = [r.yaw_settle_s if r.yaw_settle_s is not None else math.nan for r in rows]
    paper = [r.paper_yaw_settle_s if r.paper_yaw_settle_s is not None else math.nan for r in rows]
    index = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(12, 4.6))
    ax.bar(index - 0.2, paper, width=0.4, label="dissertation", color="tab:gray")
    ax.bar(index + 0.2, ours, width=0.4, label="dumbdrone", color="tab:blue")
    for i, row in enumerate(rows):
        if not row.hover_pass:
            ax.text(i + 0.2, 0.2, "fail", rotation=90, ha="center", color="tab:red")
        if not row.paper_hover_pass:
            ax.text(i - 0.2, 0.2, "fail", rotation=90, ha="center", color="tab:red")
    ax.set_xticks(index, labels, rotation=45, ha="right")
    ax.set_xlabel("latency ms / loss % / jitter ms")
    ax.set_ylabel("180° yaw settling time (s)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
