"""The import direction of sims' sub-packages: experiments -> localization, nav, data -> world;
localization and nav never import each other; nothing outside experiments imports it; vo_model
and fusion never import sims; the collection format and file helpers load without torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# sub-package -> the sims sub-packages it may import (sims.executor is a leaf any of them may use)
ALLOWED = {
    "world": set(),
    "nav": {"world"},
    "localization": {"world"},
    "data": {"world", "nav"},
    "experiments": {"world", "nav", "localization", "data"},
}
# top-level modules of sims besides the package's __init__ -> what they may import
TOP_LEVEL = {"executor": set(), "collect": {"data"}, "run": {"experiments"},
             "gym_env": {"world", "nav", "localization"}}


def imported_modules(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


def test_every_sims_module_lives_in_a_sub_package_or_is_an_entry_point():
    top = sorted(p.name for p in (ROOT / "sims").glob("*.py"))
    assert top == ["__init__.py", "collect.py", "executor.py", "gym_env.py", "run.py"]
    assert sorted(p.name for p in (ROOT / "sims").iterdir() if p.is_dir() and p.name != "__pycache__") == \
        sorted(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_sub_packages_import_only_in_the_allowed_direction(package):
    bad = []
    for path in sorted((ROOT / "sims" / package).rglob("*.py")):
        for module in imported_modules(path):
            parts = module.split(".")
            if parts[0] == "sims" and len(parts) > 1 and parts[1] in ALLOWED and parts[1] != package \
                    and parts[1] not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", sorted(TOP_LEVEL))
def test_top_level_modules_import_in_the_allowed_direction(module):
    used = {m.split(".")[1] for m in imported_modules(ROOT / "sims" / f"{module}.py")
            if m.startswith("sims.") and m.split(".")[1] in ALLOWED}
    assert used <= TOP_LEVEL[module]


def test_nothing_but_the_entry_point_imports_experiments():
    users = [p.relative_to(ROOT).as_posix() for p in sorted((ROOT / "sims").rglob("*.py"))
             if "experiments" not in p.relative_to(ROOT / "sims").parts[:1] and p.name != "run.py"
             and any(m.startswith("sims.experiments") for m in imported_modules(p))]
    assert users == []


@pytest.mark.parametrize("package", ["fusion", "vo_model"])
def test_fusion_and_vo_model_never_import_sims(package):
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in sorted((ROOT / package).rglob("*.py"))
           for m in imported_modules(p) if m == "sims" or m.startswith("sims.")]
    assert not bad, "\n".join(bad)


def test_no_module_or_test_edits_sys_path_but_the_script_entry_point():
    edits = [p.relative_to(ROOT).as_posix() for d in ("sims", "tests", "fusion", "vo_model")
             for p in (ROOT / d).rglob("*.py") if "sys.path" in p.read_text() and p != Path(__file__)]
    assert edits == ["sims/run.py"]


def test_collection_format_and_world_load_without_torch():
    code = ("import sys, vo_model.schema, vo_model.files, sims.world.scene, sims.nav.episodes, "
            "sims.localization; print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
