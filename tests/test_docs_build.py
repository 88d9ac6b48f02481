"""The documentation site builds with warnings as errors (what ``make docs`` runs), in a temporary folder."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_docs_build_without_warnings(tmp_path):
    for module in ("sphinx", "numpydoc", "pydata_sphinx_theme", "sphinx_gallery"):
        pytest.importorskip(module, reason=f"{module} is not installed: the docs extra (pip install -e '.[docs]')")
    env = dict(os.environ, MPLBACKEND="Agg")
    command = [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q",
               "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(tmp_path / "html")]
    out = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-8000:]
    html = tmp_path / "html"
    assert (html / "index.html").exists() and (html / "api.html").exists()
    import pikempc

    generated = {p.stem for p in (html / "generated").glob("pikempc.*.html")}
    assert {f"pikempc.{name}" for name in pikempc.__all__} <= generated
    gallery = html / "auto_examples"
    assert (gallery / "short" / "plot_quickstart.html").exists()
    examples = {p.stem for p in (ROOT / "examples").glob("[!_]*.py") if not p.stem.startswith(("benchmark", "quickstart"))}
    assert {p.stem.removeprefix("run_") for p in (gallery / "reproductions").glob("run_*.html")} >= examples
    # every reproduction page shows at least one figure of its --quick run (scraped into _images)
    without = {}
    for name in sorted(examples):
        page = gallery / "reproductions" / f"run_{name}.html"
        sources = re.findall(r'<img[^>]*\ssrc="([^"]*sphx_glr_run_' + re.escape(name) + r'_\d+\.png)"', page.read_text())
        if not sources or not all((page.parent / src).resolve().is_file() for src in sources):
            without[name] = sources
    assert not without, f"reproduction pages without a figure image (src found: {without})"
