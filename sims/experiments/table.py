"""The modality-drop experiment of the paper's Table 1, in this world.

    python -m sims.experiments --episodes 100 --workers 2
    python -m sims.experiments --episodes 1000 --executor ray --ray-address auto   # a Ray cluster

runs every row (a localization mode, the modalities it loses, the VOT checkpoint) on one fixed list
of episodes and writes OUT/table.md (the Markdown table the README includes), OUT/table.json
(per-row means and the settings) and OUT/episodes.jsonl (one line per finished episode). The JSONL
file is also the resume point: an interrupted run started again with the same settings skips the
episodes it already has, so nothing finished is lost. `--readme README.md` rewrites the part of the
README between the experiment-table markers with the new table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path

from sims.executor import add_executor_args
from sims.experiments.cli import add_backend_arg, check_episode_args, require_checkpoint
from sims.experiments.columns import COLUMNS as ALL_COLUMNS
from sims.experiments.provenance import checkpoint_digest, code_fingerprint
from sims.localization import LocalizationMode, LocalizerSpec
from sims.localization.refined import RefineFloors
from sims.experiments.faults import Modality
from sims.world.types import Split
from vo_model.files import atomic_write

__all__ = ["ExperimentRow", "MODELS", "ABLATIONS", "RunOrder", "default_rows", "model_checkpoints",
           "run_order", "row_summaries", "format_markdown", "splice_readme", "main"]

README_BEGIN = "<!-- experiments:begin (written by python -m sims.experiments --readme) -->"
README_END = "<!-- experiments:end -->"

# The experiment table leaves out collisions: its rows compare localization, not driving.
COLUMNS = tuple(c for c in ALL_COLUMNS if c[0] != "collisions")


@dataclass(frozen=True)
class ExperimentRow:
    """One row: `mode` with `drop` (modalities localization never gets) and, for VO and FUSED,
    the VOT checkpoint named `model` ("inv" or "noinv"; "" for the other modes); `refine`: FUSED
    with the dense RGB-D refinement of each VOT increment ("fused+refine"; plain "fused" rows
    are the paper's); `accel`: WHEEL_IMU and FUSED also fuse the accelerometer with zero-velocity
    updates at the action boundaries ("+accel"; the paper's rows have no accelerometer);
    `floors`: the refinement's covariance with the loop's floors (`RefineFloors`; "+depthfit" for
    DEPTH_FIT, "+floors" for GLOBAL; NONE, the pair-level calibration, by default); `rgb_only`:
    the refinement also aligns pairs without depth ("+rgbalign"; by default the RGB-only VOT is
    fused as it is); `compass`: FUSED also fuses the Manhattan-world compass's heading of each
    RGB frame ("+compass", `vo_model.manhattan`); `background`: the refinement runs in a child
    process while the robot acts, each step's alignment fused one step late ("+bg",
    `sims.localization.background`); `travel`: the alignment of a FORWARD step also gets the
    length of the translation the wheels measured ("+travel", `sims.localization.refined.wheel_travel`)."""

    mode: LocalizationMode
    drop: frozenset[Modality] = frozenset()
    model: str = ""
    refine: bool = False
    accel: bool = False
    floors: RefineFloors = RefineFloors.NONE
    rgb_only: bool = False
    compass: bool = False
    background: bool = False
    travel: bool = False

    def spec(self, backend: str, checkpoint: str | None) -> LocalizerSpec:
        """The localizer this row runs, with fusion `backend` and the VOT at `checkpoint` (None
        for the rows without a model)."""
        return LocalizerSpec(self.mode, backend, checkpoint if self.model else None,
                             refine=self.refine, accel=self.accel, refine_floors=self.floors,
                             refine_rgb_only=self.rgb_only, compass=self.compass,
                             refine_background=self.background, refine_travel=self.travel)

    @property
    def name(self) -> str:
        suffix = {RefineFloors.NONE: "", RefineFloors.GLOBAL: "+floors", RefineFloors.DEPTH_FIT: "+depthfit"}
        parts = [self.mode.value + ("+refine" if self.refine else "") + ("+rgbalign" if self.rgb_only else "")
                 + ("+accel" if self.accel else "") + suffix[self.floors] + ("+compass" if self.compass else "")
                 + ("+bg" if self.background else "") + ("+travel" if self.travel else "")]
        if self.model:
            parts.append(f"({self.model})")
        if self.drop:
            parts.append("- " + "+".join(sorted(m.value for m in self.drop)))
        return " ".join(parts)


VISION_DROPS = (frozenset(), frozenset({Modality.RGB}), frozenset({Modality.DEPTH}))
ALL_VISION = frozenset({Modality.RGB, Modality.DEPTH})

# The VOTs of the table, by row label: the shipped checkpoint of each (vo_model/weights/NAME).
# inv: trained with modality invariance (the shipped default); noinv: the same on RGB+depth only;
# the ablations of the paper's claims, same data, recipe and steps as inv: noact never sees the
# action (paper Table 1), depth and rgb have one modality only (paper Table 2).
MODELS = {"inv": "vot_tiny", "noinv": "vot_tiny_noinv", "noact": "vot_tiny_noact",
          "depth": "vot_tiny_depth", "rgb": "vot_tiny_rgb"}
ABLATIONS = ("noact", "depth", "rgb")


def default_rows(models: tuple[str, ...] = tuple(MODELS)) -> list[ExperimentRow]:
    """oracle, blind, wheel_imu; then per model of the modality-drop study (inv, noinv): vo, fused
    and fused+refine x {nothing, RGB, depth dropped}; the action token alone (vo (inv) with all
    vision dropped: the paper's "blind + act"); then vo and fused per ablation model; then
    wheel_imu, fused and fused+refine with the accelerometer (wheel_imu+accel is also fused+accel
    with all vision dropped), fused+refine+accel with RGB or depth dropped, and with depth dropped
    also aligning the RGB-only pairs (`rgb_only`); then fused+refine with the depth-fit
    floors, without and with the accelerometer; then fused+refine+accel with the compass, with
    nothing or depth dropped; last fused+refine+accel with the refinement in the background, with
    nothing or RGB dropped, without and with the wheels' travel for the alignment. The fused+refine rows without the accelerometer
    align RGB-only pairs freely (with depth dropped the default would make them fused's rows).

    Fused with all vision dropped is not a separate row: it is wheel_imu (the tests check that
    the two give identical estimates)."""
    rows = [ExperimentRow(LocalizationMode.ORACLE), ExperimentRow(LocalizationMode.BLIND),
            ExperimentRow(LocalizationMode.WHEEL_IMU)]
    for model in (m for m in models if m not in ABLATIONS):
        for mode in (LocalizationMode.VO, LocalizationMode.FUSED):
            rows.extend(ExperimentRow(mode, drop, model) for drop in VISION_DROPS)
        # Depth dropped, the default refinement aligns nothing (the row would be fused's): these
        # rows align the RGB-only pairs freely, as the refinement first did.
        rows.extend(ExperimentRow(LocalizationMode.FUSED, drop, model, refine=True, rgb_only=Modality.DEPTH in drop)
                    for drop in VISION_DROPS)
    if "inv" in models:
        rows.append(ExperimentRow(LocalizationMode.VO, ALL_VISION, "inv"))
    for model in (m for m in models if m in ABLATIONS):
        rows.extend(ExperimentRow(mode, frozenset(), model)
                    for mode in (LocalizationMode.VO, LocalizationMode.FUSED))
    rows.append(ExperimentRow(LocalizationMode.WHEEL_IMU, accel=True))
    if "inv" in models:
        rows.extend(ExperimentRow(LocalizationMode.FUSED, model="inv", refine=refine, accel=True)
                    for refine in (False, True))
        # What the default system (sims/run.py's fused, aligned inline) does when a modality is missing, and with
        # depth missing what the RGB-only alignment would do instead.
        rows.extend(ExperimentRow(LocalizationMode.FUSED, drop, "inv", refine=True, accel=True)
                    for drop in VISION_DROPS[1:])
        rows.append(ExperimentRow(LocalizationMode.FUSED, frozenset({Modality.DEPTH}), "inv", refine=True,
                                  accel=True, rgb_only=True))
        # The refinement with the depth-fit floors on its covariance (opt-in in the localizer).
        rows.extend(ExperimentRow(LocalizationMode.FUSED, model="inv", refine=True, accel=accel,
                                  floors=RefineFloors.DEPTH_FIT) for accel in (False, True))
        # The default system with the Manhattan-world compass on every RGB frame (fused reads it
        # by default on the steps without depth, so the depth-dropped row is what sims/run.py runs;
        # the rows above keep it off). RGB dropped, it reads nothing: that row would be one above.
        rows.extend(ExperimentRow(LocalizationMode.FUSED, drop, "inv", refine=True, accel=True, compass=True)
                    for drop in (frozenset(), frozenset({Modality.DEPTH})))
        # The refinement in the background (fused one step late), what sims/run.py's fused runs.
        # Depth dropped, nothing is aligned, so that row would be the one without it.
        rows.extend(ExperimentRow(LocalizationMode.FUSED, drop, "inv", refine=True, accel=True, background=True)
                    for drop in VISION_DROPS[:2])
        # The same with the wheels' travel for the alignment of each FORWARD step.
        rows.extend(ExperimentRow(LocalizationMode.FUSED, drop, "inv", refine=True, accel=True, background=True,
                                  travel=True) for drop in VISION_DROPS[:2])
    return rows


class RunOrder(Enum):
    """The order in which a run hands out its (row, episode) pairs. It decides only what a run cut
    short leaves behind, never an episode's result."""

    EPISODES = "episodes"
    """Episode-major: every row advances together, so a cut run leaves every row with about the
    same episodes (partial rows that compare like with like)."""
    ROWS = "rows"
    """Row-major: each row's episodes before the next row's, so a cut run leaves whole rows done
    (for long reruns of several rows)."""


def run_order(pairs: list[tuple[str, int]], order: RunOrder) -> list[tuple[str, int]]:
    """`pairs` of (row name, episode index in the episode list) sorted for `order`: by episode
    then row for EPISODES, by row then episode for ROWS; rows keep their order of first appearance."""
    rank = {}
    for name, _ in pairs:
        rank.setdefault(name, len(rank))
    if order is RunOrder.EPISODES:
        return sorted(pairs, key=lambda p: (p[1], rank[p[0]]))
    return sorted(pairs, key=lambda p: (rank[p[0]], p[1]))


def _settings(args: argparse.Namespace) -> dict:
    """The run-wide settings that decide an episode's result; a resumed run must match them. What
    produced each episode (code and checkpoint) is recorded per episode (`Provenance`)."""
    return {"split": args.split, "seed": args.seed, "episodes": args.episodes, "max_steps": args.max_steps,
            "backend": args.backend}


@dataclass(frozen=True)
class Provenance:
    """What produced one episode record: `code` (sims.experiments.provenance.code_fingerprint;
    "" for records written before it was logged) and `checkpoint` (the VOT's digest; "" for rows
    without a VOT)."""

    code: str
    checkpoint: str

    @classmethod
    def of_record(cls, rec: dict, header: dict, row: ExperimentRow | None) -> Provenance:
        if "provenance" in rec:
            return cls(**rec["provenance"])
        # A log written before per-episode provenance: the checkpoints were run-wide settings.
        legacy = header.get("settings", {}).get("checkpoints", {})
        return cls("", legacy.get(row.model, "") if row is not None and row.model else "")


@dataclass
class ExperimentLog:
    """The episodes a previous run left in OUT/episodes.jsonl, keyed by (row name, episode id),
    with the provenance of each."""

    header: dict
    records: dict[tuple[str, int], dict]
    provenance: dict[tuple[str, int], Provenance]

    def stale(self, rows: list[ExperimentRow], current: dict[str, Provenance]) -> dict[str, int]:
        """Per row name, how many of its records other code or another checkpoint produced."""
        out: dict[str, int] = {}
        names = {r.name for r in rows}
        for key, prov in self.provenance.items():
            if key[0] in names and prov != current[key[0]]:
                out[key[0]] = out.get(key[0], 0) + 1
        return out


def _load_log(path: Path, settings: dict, rows: list[ExperimentRow]) -> ExperimentLog:
    """Finished episodes of a previous run with the same settings. A run with other settings is
    refused rather than mixed in."""
    log = ExperimentLog({}, {}, {})
    if not path.is_file():
        return log
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        # An interruption cut the last line short: drop it so that appends start on a new line.
        raw = raw[:raw.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(raw))
    by_name = {r.name: r for r in rows}
    for i, line in enumerate(raw.decode().splitlines()):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise ValueError(f"{path}: line {i + 1} is not JSON; delete the file to start over") from None
        if i == 0:
            found = {k: v for k, v in rec.get("settings", {}).items() if k != "checkpoints"}
            if found != settings:
                raise ValueError(f"{path} holds a run with other settings ({found}); "
                                 f"use another --out or delete it")
            log.header = rec
            continue
        key = (rec["row"], int(rec["episode_id"]))
        log.records[key] = rec
        log.provenance[key] = Provenance.of_record(rec, log.header, by_name.get(rec["row"]))
    return log


def _task(args_tuple: tuple) -> tuple[str, dict]:
    """(row name, an EpisodeTask) -> (row name, the episode's summary): the unit each worker or
    Ray task runs."""
    from sims.experiments.runner import run_task

    row_name, task = args_tuple
    result = run_task(task)
    return row_name, result.summary()


def row_summaries(rows: list[ExperimentRow], records: dict[tuple[str, int], dict],
                  episode_ids: list[int]) -> list[dict]:
    """Per-row means over `episode_ids` (rows missing an episode are marked incomplete)."""
    out = []
    for row in rows:
        recs = [records[(row.name, e)] for e in episode_ids if (row.name, e) in records]
        summary = {"row": row.name, "mode": row.mode.value, "drop": sorted(m.value for m in row.drop),
                   "model": row.model, "episodes": len(recs), "complete": len(recs) == len(episode_ids)}
        for key, _ in COLUMNS:
            summary[key] = float(sum(r[key] for r in recs) / len(recs)) if recs else float("nan")
        out.append(summary)
    return out


def format_markdown(summaries: list[dict], settings: dict) -> str:
    """The table, with a line saying what it was measured on."""
    head = "| row | episodes | " + " | ".join(h for _, h in COLUMNS) + " |"
    lines = [f"{settings['episodes']} fixed {settings['split']} episodes (seed {settings['seed']}), "
             f"at most {settings['max_steps']} steps, fusion backend {settings['backend']}; "
             f"`inv`: the shipped VOT trained with modality invariance, `noinv`: the same model trained "
             f"on RGB+depth only; `- rgb` / `- depth`: the modality localization never gets "
             f"(the policy's depth map keeps it). fused with all vision gone is wheel_imu."
             + (" `vo (inv) - depth+rgb`: the action token alone."
                if any(s["row"] == "vo (inv) - depth+rgb" for s in summaries) else "")
             + (" `noact`: trained without the action; `depth` / `rgb`: trained on that modality "
                "alone (same data, recipe and steps as `inv`)."
                if any(s["model"] in ABLATIONS for s in summaries) else "")
             + (" `+accel`: the accelerometer fused too, with zero-velocity updates at the action "
                "boundaries." if any("+accel" in s["row"] for s in summaries) else "")
             + (" `fused+refine`: each VOT increment refined by dense RGB-D alignment (from the VOT's "
                "translation and the gyro's yaw) when the alignment's failure check passes."
                if any(s["row"].startswith("fused+refine") for s in summaries) else "")
             + (" `+compass`: the Manhattan-world compass's heading of every RGB frame fused too "
                "(`vo_model.manhattan`; fused reads it by default on the steps without depth, so with depth "
                "dropped the `+compass` row is what `sims/run.py` runs)."
                if any("+compass" in s["row"] for s in summaries) else "")
             + (" `+bg`: the alignment in a child process while the robot acts, each step's result "
                "fused at the next step (one step late)." if any("+bg" in s["row"] for s in summaries) else "")
             + (" `+travel`: the alignment of each FORWARD step without a collision also gets the length of "
                "the translation the wheels measured." if any("+travel" in s["row"] for s in summaries) else ""), "",
             head, "|---|---:|" + "---:|" * len(COLUMNS)]
    for s in summaries:
        cells = " | ".join(f"{s[k]:.3f}" if k in ("success", "spl", "soft_spl") else f"{s[k]:.2f}" for k, _ in COLUMNS)
        mark = "" if s["complete"] else " (incomplete)"
        lines.append(f"| {s['row']}{mark} | {s['episodes']} | {cells} |")
    return "\n".join(lines) + "\n"


def splice_readme(readme: Path, table: str, begin: str = README_BEGIN, end: str = README_END) -> None:
    """Replace the text between the markers `begin` and `end` of `readme` with `table`."""
    text = readme.read_text()
    if begin not in text or end not in text:
        raise ValueError(f"{readme} has no markers {begin!r} ... {end!r}")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    atomic_write(readme, head + begin + "\n" + table + end + tail)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sims.experiments", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the modality-drop experiment (oracle, blind, wheel_imu, and vo / fused with "
                    "nothing, RGB or depth dropped, for the VOT with and without invariance "
                    "training; the action token alone; vo / fused for the ablation VOTs trained "
                    "without the action or on one modality) on a fixed episode list and write a "
                    "Markdown table and a JSON.",
        epilog="Examples:\n"
               "  python -m sims.experiments --episodes 100 --workers 2 --readme README.md\n"
               "  python -m sims.experiments --episodes 2 --rows oracle 'fused (inv)' --out runs/try\n\n"
               "Interrupted runs resume from OUT/episodes.jsonl when started again with the same "
               "settings.")
    ap.add_argument("--episodes", type=int, default=100, help="episodes per row (default 100)")
    ap.add_argument("--split", choices=[s.value for s in Split], default="val", help="scene split (default val)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fixed episode list (default 0)")
    ap.add_argument("--checkpoint", default=None,
                    help="VOT trained with modality invariance ('inv'; default: the shipped one)")
    ap.add_argument("--noinv-checkpoint", default=None,
                    help="VOT trained without it ('noinv'; default: the shipped comparison model); "
                         "'none' leaves its rows out")
    ap.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                    help="the checkpoint of one of the table's VOTs (" + ", ".join(MODELS)
                         + "; default: the shipped ones); NAME=none leaves its rows out "
                           "(repeatable)")
    ap.add_argument("--rows", nargs="+", metavar="ROW", default=None,
                    help="only these rows, by name as in the table (default: all)")
    add_backend_arg(ap)
    ap.add_argument("--max-steps", type=int, default=500, help="step limit per episode (default 500)")
    add_executor_args(ap, "episode")
    ap.add_argument("--out", default="results/experiments", help="output folder (default results/experiments)")
    ap.add_argument("--readme", default=None, metavar="PATH",
                    help="also write the table into this README between its experiment markers")
    stale = ap.add_mutually_exclusive_group()
    stale.add_argument("--rerun-stale", action="store_true",
                       help="run again the logged episodes that other code or another checkpoint "
                            "produced (a resumed run refuses to mix them in otherwise)")
    stale.add_argument("--keep-stale", action="store_true",
                       help="keep those episodes in the table as they are")
    ap.add_argument("--order", choices=[o.value for o in RunOrder], default=RunOrder.EPISODES.value,
                    help="episodes (default): every row advances together, so a run cut short leaves "
                         "every row with about the same episodes; rows: each row is finished before "
                         "the next starts, so a run cut short leaves whole rows. Results do not "
                         "depend on it")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: write the table from the episodes OUT/episodes.jsonl already "
                         "holds (rows still missing episodes are marked incomplete)")
    return ap


def model_checkpoints(ap: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Path]:
    """Row label -> checkpoint of each VOT in the table, from --checkpoint, --noinv-checkpoint and
    --model (a model given as none is left out)."""
    given: dict[str, str | None] = {"inv": args.checkpoint, "noinv": args.noinv_checkpoint}
    for item in args.model:
        name, sep, path = item.partition("=")
        if not sep or name not in MODELS or not path:
            ap.error(f"--model: expected NAME=PATH with NAME one of {', '.join(MODELS)}, got {item!r}")
        given[name] = path
    if given["inv"] == "none":
        ap.error("--checkpoint: the inv model cannot be left out (its rows anchor the table)")
    flags = {"inv": "--checkpoint", "noinv": "--noinv-checkpoint"}
    return {name: require_checkpoint(ap, flags.get(name, f"--model {name}"), given.get(name),
                                     shipped=shipped)
            for name, shipped in MODELS.items() if given.get(name) != "none"}


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    check_episode_args(ap, args)
    checkpoints = model_checkpoints(ap, args)
    rows = default_rows(tuple(checkpoints))
    if args.rows:
        names = {r.name: r for r in rows}
        unknown = [n for n in args.rows if n not in names]
        if unknown:
            ap.error(f"--rows: unknown {unknown}; choose from {list(names)}")
        rows = [names[n] for n in args.rows]
    readme = Path(args.readme) if args.readme else None
    if readme is not None and not readme.is_file():
        ap.error(f"--readme: no file {readme}")

    from tqdm import tqdm

    from sims.executor import run_unordered
    from sims.experiments.faults import Faults
    from sims.experiments.runner import EpisodeTask
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig
    from vo_model.checkpoint import checkpoint_paths

    settings = _settings(args)
    digests = {k: checkpoint_digest(checkpoint_paths(p)[0]) for k, p in sorted(checkpoints.items())}
    current = {r.name: Provenance(code_fingerprint(), digests[r.model] if r.model else "") for r in rows}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "episodes.jsonl"
    try:
        log = _load_log(log_path, settings, rows)
    except ValueError as e:
        ap.error(str(e))
    found = log.stale(rows, current)
    if found:
        what = ", ".join(f"{name}: {n}" for name, n in sorted(found.items()))
        note = (f"{log_path}: episodes produced by other code or another checkpoint than this run's "
                f"(code {code_fingerprint()}) -- {what}")
        if args.no_run or args.keep_stale:
            print(f"note: {note}; kept", file=sys.stderr)
        elif args.rerun_stale:
            for key, prov in list(log.provenance.items()):
                if key[0] in current and prov != current[key[0]]:
                    del log.records[key], log.provenance[key]
            print(f"note: {note}; running them again", file=sys.stderr)
        else:
            ap.error(f"{note}. Pass --rerun-stale to run them again, --keep-stale to keep them, "
                     "or use another --out")
    done = log.records
    episodes = episode_list(Split(args.split), args.episodes, seed=args.seed)
    config = SimConfig()
    todo = []
    by_name = {row.name: row for row in rows}
    missing = [] if args.no_run else [(row.name, i) for row in rows for i, ep in enumerate(episodes)
                                      if (row.name, ep.episode_id) not in done]
    for name, i in run_order(missing, RunOrder(args.order)):
        row, ep = by_name[name], episodes[i]
        spec = row.spec(args.backend, str(checkpoints[row.model]) if row.model else None)
        todo.append((row.name, EpisodeTask(ep, spec, Faults(drop=row.drop), config,
                                           max_steps=args.max_steps)))
    if not log_path.is_file() or log_path.stat().st_size == 0:
        log_path.write_text(json.dumps({"settings": settings}) + "\n")
    start = time.perf_counter()
    bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr)
    with open(log_path, "a") as log_file:
        def record(row_name: str, summary: dict) -> None:
            rec = {"row": row_name, **summary, "provenance": asdict(current[row_name])}
            done[(row_name, int(summary["episode_id"]))] = rec
            log_file.write(json.dumps(rec) + "\n")
            log_file.flush()
            os.fsync(log_file.fileno())
            bar.update()

        if todo:
            for _, (row_name, summary) in run_unordered(_task, todo, args.executor, args.workers,
                                                        args.ray_address):
                record(row_name, summary)
    bar.close()
    ids = [ep.episode_id for ep in episodes]
    if args.no_run and not args.rows:  # the log's table: default rows it never ran are left out
        rows = [r for r in rows if any((r.name, e) in done for e in ids)]
    summaries = row_summaries(rows, done, ids)
    table = format_markdown(summaries, settings)
    # What stays stale: --rerun-stale has replaced what it found, --keep-stale kept it.
    report = {"settings": settings, "checkpoints": digests, "code": code_fingerprint(),
              "stale": log.stale(rows, current),
              "rows": summaries,
              # This invocation only: a resumed or --no-run pass times what it ran, not the records.
              "episodes_run_this_run": len(todo), "wall_time_s_this_run": time.perf_counter() - start}
    for name, text in (("table.json", json.dumps(report, indent=2) + "\n"), ("table.md", table)):
        atomic_write(out / name, text)
    if readme is not None:
        splice_readme(readme, table)
    print("\n" + table)
    print(f"wrote {out / 'table.md'} and {out / 'table.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
