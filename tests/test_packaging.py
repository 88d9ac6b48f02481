"""Packaging: the ready models install as ``pikempc.models`` (from the repository's models/), never
as a top-level ``models``, and ``import pikempc`` does not pull them in (ARCHITECTURE.md)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _package_dirs(top: str, name: str) -> set[str]:
    base = ROOT / top
    return {
        ".".join([name, *p.parent.relative_to(base).parts])
        for p in base.rglob("__init__.py")
        if "__pycache__" not in p.parts
    }


def test_packages_list_matches_the_directories():
    """Every package directory under pikempc/ and models/ is listed (a new subpackage must be added)."""
    listed = set(_setuptools()["packages"])
    on_disk = _package_dirs("pikempc", "pikempc") | _package_dirs("models", "pikempc.models")
    assert listed == on_disk, f"missing: {sorted(on_disk - listed)}, extra: {sorted(listed - on_disk)}"


def test_no_top_level_models_package():
    config = _setuptools()
    assert config["package-dir"] == {"pikempc.models": "models"}
    assert {p.split(".")[0] for p in config["packages"]} == {"pikempc"}
    assert config["package-data"]["pikempc.models.f16"] == ["data/*.json"]
    assert list((ROOT / "models" / "f16" / "data").glob("*.json"))


def test_models_import_as_pikempc_models_and_not_from_pikempc():
    code = (
        "import sys, importlib.util\n"
        "import pikempc\n"
        "assert not [m for m in sys.modules if m.startswith('pikempc.models')], 'import pikempc pulled in pikempc.models'\n"
        "import pikempc.models.f16, pikempc.models.unicycle, pikempc.models.spring_mass_damper, pikempc.models.cartpole\n"
        "assert pikempc.models.f16.load_data()\n"
        "print(importlib.util.find_spec('models'))\n"
    )
    # from a directory without a models/ folder: what an installed pikempc provides
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT / "tests" / "data", capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None"


def test_library_never_imports_the_ready_models():
    """pikempc/ (scanned by test_structure, models/ is not part of it) has no import of pikempc.models."""
    from package_ast import scan_package

    modules = scan_package()
    assert "pikempc.models" not in modules and not any(name.startswith("pikempc.models.") for name in modules)
    offenders = [
        f"{m.at(i.line)}: imports {i.target}"
        for m in modules.values()
        for i in m.imports
        if i.target == "pikempc.models" or i.target.startswith("pikempc.models.") or i.target.split(".")[0] == "models"
    ]
    assert not offenders, offenders


def test_importing_pikempc_leaves_the_heavy_optional_imports_for_later():
    """python-control and matplotlib are imported when first used (each worker of a study imports pikempc)."""
    import subprocess
    import sys

    code = "import sys, pikempc; print(sorted(m for m in ('control', 'matplotlib', 'matplotlib.pyplot', 'dask', 'distributed') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
