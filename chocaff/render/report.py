"""The run summary: frames per split, class shares, QC-flagged frames, failures.

Printed as a rich table at the end of a run and written to OUT/report.json.
The JSON depends only on the records and failures (no timings), so identical
runs write identical reports; timings go to the printed summary only.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, Iterable, Sequence

from chocaff.core import atomic
from chocaff.core.classes import CLASS_NAMES

REPORT_NAME = "report.json"
#: Failures listed in full in the report (all of them are in failures.jsonl).
MAX_LISTED_FAILURES = 50


def _reason_kind(reason: str) -> str:
    """A coarse bucket for counting failures ("mask has unexpected values 7, 9" -> "mask has unexpected values")."""
    text = reason.split("(")[0]
    words = [w for w in text.replace(":", " ").split() if not any(ch.isdigit() for ch in w)]
    return " ".join(words[:6]) or reason[:40]


def summarise(
    records: Iterable[Any],
    failures: Iterable[Any],
    flagged: "Sequence[Any] | None" = None,
    *,
    qc_threshold: float | None = None,
    splits: "Sequence[str] | None" = None,
    run: Any = None,
) -> dict[str, Any]:
    """The report dict. `flagged`: the QC-flagged records; if None, those with qc_iou < qc_threshold."""
    records = list(records)
    failures = list(failures)
    if flagged is None:
        flagged = [r for r in records if qc_threshold is not None and r.qc_iou is not None and r.qc_iou < qc_threshold]
    names = list(splits or []) + sorted({r.split for r in records} - set(splits or []))
    per_split = {s: 0 for s in names}
    pixels: dict[str, Counter[str]] = {s: Counter() for s in names}
    for r in records:
        per_split[r.split] += 1
        pixels[r.split].update({k: int(v) for k, v in r.class_pixels.items()})
    total_pixels = sum(pixels.values(), Counter())

    def shares(c: Counter) -> dict[str, float]:
        n = sum(c.values())
        return {k: (round(c.get(k, 0) / n, 6) if n else 0.0) for k in CLASS_NAMES}

    ious = [r.qc_iou for r in records if r.qc_iou is not None]
    summary: dict[str, Any] = {
        "frames": {"total": len(records), **per_split},
        "class_shares": {"all": shares(total_pixels), **{s: shares(pixels[s]) for s in names}},
        "qc": {
            "threshold": qc_threshold,
            "frames_with_iou": len(ious),
            "mean_iou": round(sum(ious) / len(ious), 6) if ious else None,
            "min_iou": round(min(ious), 6) if ious else None,
            "flagged": len(flagged),
            "flagged_frames": [{"frame": r.index, "object_id": r.object_id, "qc_iou": r.qc_iou} for r in
                               sorted(flagged, key=lambda r: r.index)],
        },
        "failures": {
            "count": len(failures),
            "by_reason": dict(sorted(Counter(_reason_kind(f.reason) for f in failures).items())),
            "first": [f.to_json() if hasattr(f, "to_json") else dict(f) for f in failures[:MAX_LISTED_FAILURES]],
        },
    }
    if run is not None:
        summary["run"] = {"skipped": int(run.skipped), "empty": int(getattr(run, "empty", 0)),
                          "pending": int(getattr(run, "pending", 0)), "interrupted": bool(run.interrupted),
                          "warnings": list(getattr(run, "warnings", ()))}
    return summary


def write_report(out: "str | Path", summary: dict[str, Any]) -> Path:
    path = Path(out) / REPORT_NAME
    atomic.write_json(path, summary)
    return path


def print_summary(summary: dict[str, Any], *, seconds: float | None = None, frames_done: int | None = None,
                  console: Any = None) -> None:
    """A compact table: frames and class shares per split, then QC and failures."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console(stderr=False)
    table = Table(title="chocaff render", show_lines=False)
    table.add_column("split")
    table.add_column("frames", justify="right")
    for name in CLASS_NAMES:
        table.add_column(name, justify="right")
    for split, n in summary["frames"].items():
        if split == "total":
            continue
        sh = summary["class_shares"].get(split, {})
        table.add_row(split, str(n), *(f"{100 * sh.get(c, 0):.2f}%" for c in CLASS_NAMES))
    sh = summary["class_shares"]["all"]
    table.add_row("[bold]total[/bold]", f"[bold]{summary['frames']['total']}[/bold]",
                  *(f"{100 * sh.get(c, 0):.2f}%" for c in CLASS_NAMES))
    console.print(table)
    qc = summary["qc"]
    if qc["frames_with_iou"]:
        console.print(f"QC: mean IoU {qc['mean_iou']:.4f}, min {qc['min_iou']:.4f}; "
                      f"{qc['flagged']} frame(s) below {qc['threshold']}"
                      + (": " + ", ".join(f["frame"] for f in qc["flagged_frames"][:10]) if qc["flagged"] else "")
                      + (" ..." if qc["flagged"] > 10 else ""))
    for warning in summary.get("run", {}).get("warnings", []):
        console.print(f"[yellow]warning:[/yellow] {warning}")
    fails = summary["failures"]
    if fails["count"]:
        console.print(f"[red]{fails['count']} frame(s) failed[/red] (see failures.jsonl):")
        for reason, n in fails["by_reason"].items():
            console.print(f"  {n:>6}  {reason}")
    else:
        console.print("no failures")
    n = summary["frames"]["total"] if frames_done is None else frames_done
    if seconds is not None and n:
        console.print(f"{n} frames processed in {seconds:.1f} s ({n / max(seconds, 1e-9):.1f} frames/s)")
