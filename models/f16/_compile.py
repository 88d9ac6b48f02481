"""Compile a CasADi function to a shared library with the system C compiler (cached on disk)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "cache_dir"]


def cache_dir() -> Path:
    """Directory of compiled libraries: ``$PIKEMPC_F16_CACHE`` or ``~/.cache/pikempc/f16``."""
    root = os.environ.get("PIKEMPC_F16_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "pikempc" / "f16"


def compiled(fun: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """Return ``fun`` compiled to C (same name and signature), or ``fun`` itself without a compiler.

    The generated source is hashed, so an unchanged function is compiled only once.
    """
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        return fun
    with tempfile.TemporaryDirectory() as tmp:
        src_tmp = Path(tmp) / f"{fun.name()}.c"
        cg = ca.CodeGenerator(src_tmp.name, {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        code = src_tmp.read_text()
    digest = hashlib.sha256((code + " ".join(flags)).encode()).hexdigest()[:16]
    out = cache_dir()
    out.mkdir(parents=True, exist_ok=True)
    lib = out / f"{fun.name()}_{digest}.so"
    if not lib.exists():
        src = out / f"{fun.name()}_{digest}.c"
        src.write_text(code)
        tmp_lib = lib.with_suffix(f".{os.getpid()}.tmp")
        try:
            subprocess.run([cc, *flags, "-fPIC", "-shared", str(src), "-o", str(tmp_lib), "-lm"],
                           check=True, capture_output=True, text=True)
        except subprocess.CalledProcessError as exc:  # keep working, only slower
            warnings.warn(f"compiling {fun.name()} failed, using CasADi's VM: {exc.stderr[:500]}", RuntimeWarning)
            return fun
        os.replace(tmp_lib, lib)
    return ca.external(fun.name(), str(lib))
