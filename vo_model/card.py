"""Write a checkpoint's model card from its sidecar and evaluation results (never typed by hand).

``python -m vo_model.card --checkpoint PATH --eval EVAL.json [--compare NAME=EVAL.json] --out CARD.md``

The evaluation files are those of ``python -m vo_model.evaluate --json``. The card states the
config, the data and training time recorded in the checkpoint, the per-action errors against the
action prior, the calibration, and the release targets with a pass/fail per row.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .checkpoint import checkpoint_paths
from .evaluate import markdown_table

TURN_AND_FORWARD = ("FORWARD", "LEFT", "RIGHT")


def target_rows(res: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for the release targets (the first release's, then those of
    ``accuracy_rows``): both modalities: translation error (mean of |dx|, |dy|) <= 1/3 of the action prior's and
    dyaw error <= 1/3 of the prior's for every action; RGB only and depth only: better than the
    prior; 2-sigma coverage per axis within 0.80-0.98 (both modalities)."""
    rows = []
    both = res["subsets"].get("rgb+depth", {}).get("per_action", {})
    for act in TURN_AND_FORWARD:
        m = both.get(act)
        if m is None:
            continue
        t, tp = (m["mae"][0] + m["mae"][1]) / 2, (m["prior_mae"][0] + m["prior_mae"][1]) / 2
        rows.append((f"{act} translation <= 1/3 prior (rgb+depth)", f"{t:.2f} vs {tp:.2f} cm ({t / tp:.2f}x)",
                     t <= tp / 3))
        rows.append((f"{act} dyaw <= 1/3 prior (rgb+depth)", f"{m['mae'][2]:.2f} vs {m['prior_mae'][2]:.2f} deg "
                     f"({m['mae'][2] / m['prior_mae'][2]:.2f}x)", m["mae"][2] <= m["prior_mae"][2] / 3))
        cov = m["frac2"]
        rows.append((f"{act} 2-sigma coverage in 0.80-0.98 (rgb+depth)", "/".join(f"{c:.2f}" for c in cov),
                     all(0.80 <= c <= 0.98 for c in cov)))
    for sub in ("rgb", "depth"):
        per = res["subsets"].get(sub, {}).get("per_action", {})
        for act in TURN_AND_FORWARD:
            m = per.get(act)
            if m is None:
                continue
            err, prior = sum(m["mae"]), sum(m["prior_mae"])
            rows.append((f"{act} {sub} only better than prior (sum of MAEs)", f"{err:.2f} vs {prior:.2f}",
                         err < prior))
    return rows + accuracy_rows(res)


def _translation(mae: Sequence[float]) -> float:
    """Mean of the dx and dy MAEs (cm)."""
    return (mae[0] + mae[1]) / 2


def accuracy_rows(res: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for the absolute targets of a VOT that starts a geometric
    refinement and stands in when it fails: both modalities, every action: mean of the dx, dy
    MAEs <= 1.0 cm, dyaw MAE <= 0.4 deg, 2-sigma coverage per axis in 0.85-0.99 and NEES in
    2.5-3.5; depth only: translation and dyaw MAE within 1.15x of both modalities'; RGB only:
    FORWARD translation <= 0.6x the prior's."""
    rows = []
    subsets = res["subsets"]
    both = subsets.get("rgb+depth", {}).get("per_action", {})
    depth = subsets.get("depth", {}).get("per_action", {})
    for act in TURN_AND_FORWARD:
        m = both.get(act)
        if m is None:
            continue
        t = _translation(m["mae"])
        rows.append((f"{act} mean dx, dy MAE <= 1.0 cm (rgb+depth)", f"{t:.2f} cm", t <= 1.0))
        rows.append((f"{act} dyaw MAE <= 0.4 deg (rgb+depth)", f"{m['mae'][2]:.2f} deg",
                     m["mae"][2] <= 0.4))
        rows.append((f"{act} 2-sigma coverage in 0.85-0.99 (rgb+depth)",
                     "/".join(f"{c:.2f}" for c in m["frac2"]),
                     all(0.85 <= c <= 0.99 for c in m["frac2"])))
        rows.append((f"{act} NEES in 2.5-3.5 (rgb+depth)", f"{m['nees']:.2f}",
                     2.5 <= m["nees"] <= 3.5))
        d = depth.get(act)
        if d is not None:
            rt, ry = _translation(d["mae"]) / t, d["mae"][2] / m["mae"][2]
            rows.append((f"{act} depth only within 1.15x of rgb+depth (translation, dyaw)",
                         f"{rt:.2f}x, {ry:.2f}x", rt <= 1.15 and ry <= 1.15))
    fw = subsets.get("rgb", {}).get("per_action", {}).get("FORWARD")
    if fw is not None:
        t, tp = _translation(fw["mae"]), _translation(fw["prior_mae"])
        rows.append(("FORWARD rgb only translation <= 0.6x prior", f"{t:.2f} vs {tp:.2f} cm "
                     f"({t / tp:.2f}x)", t <= 0.6 * tp))
    return rows


def refinement_rows(m: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) of the geometric refinement started from this VOT (the "used"
    increments of ``vo_model.evaluate_refine``, RGB+D): FORWARD mean of the dx, dy MAEs <= 0.30
    cm, turns <= 0.6 cm, dyaw <= 0.1 deg and fails <= 0.5 % for every action."""
    rows = []
    per = m.get("rgbd", {}).get("per_action", {})
    for act in TURN_AND_FORWARD:
        a = per.get(act)
        if a is None:
            continue
        used = a["used"]
        t, limit = _translation(used["mae"]), 0.30 if act == "FORWARD" else 0.6
        rows.append((f"{act} refined mean dx, dy MAE <= {limit:.2f} cm (RGB+D)", f"{t:.2f} cm",
                     t <= limit))
        rows.append((f"{act} refined dyaw MAE <= 0.1 deg (RGB+D)", f"{used['mae'][2]:.3f} deg",
                     used["mae"][2] <= 0.1))
        rows.append((f"{act} refined fails <= 0.5 % (RGB+D)", f"{100 * used['fail']:.1f} %",
                     used["fail"] <= 0.005))
    return rows


def refinement_section(name: str, m: dict[str, Any]) -> list[str]:
    """Card lines for one ``vo_model.evaluate_refine --json`` result: its table and targets."""
    from .evaluate_refine import markdown_table as refine_table

    samples = sum(a["n"] for a in next(iter(m.values()))["per_action"].values())
    lines = ["", f"## Geometric refinement started from this VOT: {name}", "",
             refine_table(m, samples), "", "| target | measured | met |", "|---|---|---|"]
    return lines + [f"| {t} | {v} | {'yes' if ok else 'no'} |" for t, v, ok in refinement_rows(m)]


def render(checkpoint: str, eval_res: dict[str, Any], compare: dict[str, dict[str, Any]],
           notes: Sequence[str] = (), refine: dict[str, dict[str, Any]] | None = None) -> str:
    tensors, sidecar_path = checkpoint_paths(checkpoint)
    sidecar = json.loads(sidecar_path.read_text())
    cfg = sidecar.get("config", {})
    meta = sidecar.get("metadata", sidecar)
    ts = meta.get("train_state", {})
    tc = meta.get("train_config", {})
    lines = [f"# Model card: {tensors.stem}", ""]
    lines.append("Visual Odometry Transformer (after Memmel, Bachmann, Zamir, CVPR 2023) with a learned "
                 "full covariance. Input: two consecutive RGB and/or depth frames and the action; output: "
                 "the SE(2) increment (dx, dy, dyaw) of the body at t1 in the body frame at t0 (REP-103, "
                 "metres and radians) and its 3x3 covariance.")
    lines += ["", "## Config", "", "```json", json.dumps(cfg, indent=1, sort_keys=True), "```", ""]
    lines += ["## Training", ""]
    lines.append(f"- data: {', '.join(meta.get('data', [])) or 'see the training command'}; "
                 f"validation: {', '.join(meta.get('val_data', [])) or '-'}")
    lines.append(f"- epochs completed: {ts.get('epoch', '?')} of {tc.get('epochs', '?')}, "
                 f"{ts.get('global_step', '?')} steps of batch {tc.get('batch_size', '?')}, lr {tc.get('lr', '?')}")
    if meta.get("init"):
        lines.append(f"- initialised from: {meta['init']} (fine-tuned: the data, steps, time and subsets in "
                     "these lines are the fine-tune's)")
    if "elapsed_s" in ts:
        lines.append(f"- training time: {ts['elapsed_s'] / 60:.1f} min of wall clock on a 2-core CPU")
    lines.append(f"- modality subsets per batch: {tc.get('modality_probs', '?')}; geometric invariance "
                 f"(swapped turns): {tc.get('invariance', '?')}; mirror augmentation: {tc.get('mirror', '?')}"
                 # sittings before the choice flipped the array about its centre
                 + (f" about the {tc.get('mirror_axis', 'image_centre')} column"
                    if tc.get('mirror', 'none') not in ('none', False) else ""))
    lines += [f"- {n}" for n in notes]
    lines += ["", "## Evaluation (held-out val scenes)", "", markdown_table(eval_res), ""]
    lines += ["## Release targets", "", "| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t} | {m} | {'yes' if ok else 'no'} |" for t, m, ok in target_rows(eval_res)]
    for name, res in (refine or {}).items():
        lines += refinement_section(name, res)
    for name, res in compare.items():
        lines += ["", f"## For comparison: {name}", "", markdown_table(res)]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vo_model.card", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--eval", required=True, help="evaluation JSON of this checkpoint")
    ap.add_argument("--compare", nargs="*", default=[], metavar="NAME=JSON",
                    help="other evaluations to append, e.g. 'without modality invariance=eval.json'")
    ap.add_argument("--refine", nargs="*", default=[], metavar="NAME=JSON",
                    help="results of python -m vo_model.evaluate_refine --json to add as "
                         "geometric-refinement sections, e.g. 'val, 341x192=refine_val.json'")
    ap.add_argument("--note", action="append", default=[], help="a line to add under Training (repeatable)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    named: dict[str, dict[str, dict[str, Any]]] = {"--compare": {}, "--refine": {}}
    for flag, items in (("--compare", args.compare), ("--refine", args.refine)):
        for item in items:
            name, _, path = item.rpartition("=")
            if not name or not Path(path).is_file():
                ap.error(f"{flag}: expected NAME=JSON with an existing file, got {item!r}")
            named[flag][name] = json.loads(Path(path).read_text())
    text = render(args.checkpoint, json.loads(Path(args.eval).read_text()), named["--compare"],
                  args.note, named["--refine"])
    Path(args.out).write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
