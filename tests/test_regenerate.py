"""results/regenerate.sh stays in step with the code and the records: every command of its dry
run names a module that exists, every experiment row it asks for is a row `sims.experiments`
knows, and every file it reads from results/ is there."""

from __future__ import annotations

import importlib.util
import shlex
import subprocess
from pathlib import Path

from sims.experiments.table import MODELS, build_parser, default_rows

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "results" / "regenerate.sh"


def _commands() -> list[list[str]]:
    out = subprocess.run(["bash", str(SCRIPT), "--dry-run"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return [shlex.split(line) for line in out.splitlines()
            if line.startswith("python ") or line.startswith("cp ")]


def test_steps_are_listed_in_order():
    out = subprocess.run(["bash", str(SCRIPT), "--list"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    numbers = [int(line.split(".")[0]) for line in out.splitlines() if line.strip()]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 8
    bad = subprocess.run(["bash", str(SCRIPT), "--dry-run", "no_such_step"], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode != 0


def test_dry_run_commands_name_real_modules_rows_and_records():
    commands = _commands()
    modules = {c[2] for c in commands if c[0] == "python"}
    assert {"sims.experiments", "vo_model.card", "vo_model.evaluate"} <= modules
    for m in modules:
        assert importlib.util.find_spec(m) is not None, m
    known = {r.name for r in default_rows(tuple(MODELS))}
    experiments = [c for c in commands if c[:3] == ["python", "-m", "sims.experiments"]]
    assert experiments
    for c in experiments:
        args = build_parser().parse_args(c[3:])
        assert not set(args.rows or ()) - known, set(args.rows) - known
    # The cards' comparison and refinement files the script reads but does not itself write.
    written = {c[c.index("--json") + 1] for c in commands if "--json" in c}
    written |= {c[-1] for c in commands if c[0] == "cp"}
    for c in commands:
        if c[:3] != ["python", "-m", "vo_model.card"]:
            continue
        for arg in c:
            if "=results/" in arg:
                path = arg.rsplit("=", 1)[1]
                assert path in written or (ROOT / path).is_file(), path
