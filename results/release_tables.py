"""The tables a release's summary prints (results/release_*/summary.py): navigation rows now
against the same rows at a commit before the release, and the default localizer's consistency.
Figures come from the records (table.json of a table folder, consistency.json of a consistency
run); the before-records from `git show REV:PATH`.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["ROOT", "show", "rows_of", "consistency_cells", "print_rows", "print_consistency", "release_provenance"]


def rows_of(table: dict) -> dict[str, dict]:
    """A table.json's rows by name."""
    return {r["row"]: r for r in table["rows"]}


@functools.lru_cache(maxsize=None)
def show(rev: str, path: str) -> str:
    """The text of PATH (relative to the repository) at commit `rev`."""
    return subprocess.check_output(["git", "show", f"{rev}:{path}"], cwd=ROOT, text=True)


def consistency_cells(r: dict, sep: str = " | ") -> str:
    """NEES mean / median, the band shares and the 2-sigma shares of a consistency.json, `sep` between."""
    x, y, yaw = r["two_sigma"]
    return sep.join([f"{r['nees_mean']:.2f} / {r['nees_median']:.2f}",
                     f"{100 * r['band_inside']:.0f} / {100 * r['band_above']:.0f} / {100 * r['band_below']:.0f} %",
                     f"{x:.2f} / {y:.2f} / {yaw:.2f}"])


def print_rows(rows: Iterable[tuple[str, ...]], rev: str, before_header: str,
               current: tuple[str, str] | None = None) -> None:
    """One line per (label, table folder, row[, before folder]) whose row ran again (complete, not
    stale) in results/FOLDER/table.json: its figures, then S / SPL / goal error of the row in
    results/BEFORE_FOLDER/table.json (default: FOLDER itself) at `rev` ("—" where that record
    lacks the row). `current`:
    (episode-code fingerprint, digest of the invariant VOT) of the release, or None; with it a
    table last written at other code or with another VOT is skipped (a table learns that a new
    checkpoint made its rows stale only when it is written again)."""
    print(f"| split | row | S | SPL | SoftSPL | d_g m | ATE m | goal err m | {before_header}: S / SPL / goal err |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for label, folder, row, *rest in rows:
        before = rest[0] if rest else folder
        now = json.loads((ROOT / "results" / folder / "table.json").read_text())
        r = rows_of(now).get(row)
        if r is None or row in now.get("stale", {}) or not r.get("complete", False):
            continue  # not run again (yet)
        if current is not None and (now.get("code"), now.get("checkpoints", {}).get("inv")) != current:
            continue  # the table was not written again since the release
        b = rows_of(json.loads(show(rev, f"results/{before}/table.json"))).get(row)
        was = "—" if b is None else f"{b['success']:.3f} / {b['spl']:.3f} / {b['goal_error']:.2f}"
        print(f"| {label} | {row} | {r['success']:.3f} | {r['spl']:.3f} | {r['soft_spl']:.3f} | "
              f"{r['distance_to_goal']:.2f} | {r['ate']:.2f} | {r['goal_error']:.2f} | {was} |")


def print_consistency(entries: Iterable[tuple[str, Path, str | None]], rev: str, before_header: str) -> None:
    """One line per (label, consistency folder, before-record path at `rev` or None) whose folder
    holds a consistency.json."""
    print("| split | default localizer's consistency | NEES mean / median | averaged NEES in band / above / "
          f"below | within 2 sigma x / y / yaw | {before_header}: the same |")
    print("|---|---|---|---|---|---|")
    for label, folder, before in entries:
        path = folder / "consistency.json"
        if not path.is_file():
            continue
        now = json.loads(path.read_text())
        was = "—" if before is None else consistency_cells(json.loads(show(rev, before)), "; ")
        print(f"| {label} | S {now['success']:.2f}, {now['steps']} steps | {consistency_cells(now)} | {was} |")


def release_provenance() -> tuple[str, str]:
    """(episode-code fingerprint, digest of vo_model/weights/vot_tiny) of the working tree."""
    sys.path.insert(0, str(ROOT))
    from sims.experiments.provenance import checkpoint_digest, code_fingerprint

    return code_fingerprint(), checkpoint_digest(ROOT / "vo_model" / "weights" / "vot_tiny.safetensors")
