"""What `umi2robot convert` shows: a progress bar per session (its stage) and the summary table."""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from umi2robot.convert.batch import convert_batch, session_keys
from umi2robot.convert.job import STAGES
from umi2robot.outputs import OutputError
from umi2robot.pipeline import PipelineConfig, RunSettings


def run_convert(sessions: list[Path], out: Path, config: PipelineConfig, *, workers: int, executor: str,
                address: str | None, run: RunSettings = RunSettings()) -> int:
    """Returns the exit code: 0 all converted, 2 some failed, 1 nothing could be written."""
    console = Console(stderr=True)
    start = time.perf_counter()
    progress = Progress(TextColumn("{task.fields[key]:<24}"), BarColumn(bar_width=24), TextColumn("{task.fields[stage]}"),
                        TimeElapsedColumn(), console=console, transient=False)
    rows = {key: progress.add_task("", total=len(STAGES), key=key, stage="waiting") for key in session_keys(sessions)}

    def on_event(key: str, kind: str, detail: str) -> None:
        if key == "*":
            console.print(f"[yellow]{detail}[/]")
            return
        row = rows[key]
        if kind == "stage":
            done = STAGES.index(detail) if detail in STAGES else 0
            progress.update(row, completed=done, stage=detail)
        elif kind == "done":
            progress.update(row, completed=len(STAGES), stage="[green]done")
        elif kind == "skipped":
            progress.update(row, completed=len(STAGES), stage="[cyan]done earlier (resumed)")
        elif kind == "changed":
            console.print(f"[yellow]{key}: converting again: {detail}[/]")
        elif kind == "failed":
            progress.update(row, stage=f"[red]failed: {detail.splitlines()[0][:60]}")

    try:
        with progress:
            result = convert_batch(sessions, out, config, executor=executor, workers=workers, address=address,
                                   on_event=on_event, run=run)
    except OutputError as e:
        console.print(f"[red]error: {e}[/]")
        return 1
    table = Table(title=f"umi2robot convert → {out}")
    for column in ("sessions converted", "failed", "hours", "episodes", "frames", "feasible", "time"):
        table.add_column(column, justify="right")
    hours = sum(c["seconds"] for c in result.converted) / 3600
    frames = sum(c["frames"] for c in result.converted)
    feasible = (sum(c["feasible_fraction"] * c["frames"] for c in result.converted) / frames) if frames else 0.0
    table.add_row(str(len(result.converted)), str(len(result.failed)), f"{hours:.3f}",
                  str(sum(c["episodes"] for c in result.converted)), str(sum(c["episode_frames"] for c in result.converted)),
                  f"{feasible:.1%}", f"{time.perf_counter() - start:.1f} s")
    console.print(table)
    for c in result.converted:
        t = c["timing_s"]
        console.print(f"  {c['session']}: {c['episodes']} episodes, {c['episode_frames']}/{c['frames']} frames kept; "
                      + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    for session, reason in result.failed.items():
        console.print(f"[red]  failed {session}: {reason}[/]")
    if result.info is None:
        console.print("[red]no dataset written: no session gave an episode[/]")
        return 1
    console.print(f"wrote {out} (LeRobot {result.info['codebase_version']}); per-session reports in {out}/meta/reports/")
    return 2 if result.failed else 0
