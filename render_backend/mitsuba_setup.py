"""Mitsuba 3 and Dr.Jit set up at run time: a libLLVM that works, and the variant this machine runs.

Dr.Jit's LLVM backend loads libLLVM itself (DRJIT_LIBLLVM_PATH). A bad one does
not fail politely: Debian 12's libLLVM 15 aborts the process ("Cannot select
fminimum") at the first kernel. So each candidate is tried once in a child
process, the answer cached per library file, and the first that runs a kernel
is used. Importing this module imports neither Dr.Jit nor Mitsuba.
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys
from pathlib import Path

LLVM_ENV = "DRJIT_LIBLLVM_PATH"
VARIANT_ENV = "SWATCHLAB_VARIANT"
_SEARCH_PATTERNS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
)
_PROBE = (
    "import drjit as dr\n"
    "from drjit.llvm import Float\n"
    "x = Float([0.5, 1.5, 2.5])\n"
    "y = dr.minimum(dr.erf(x), 0.9) + dr.exp(-x)\n"
    "dr.eval(y)\n"
    "assert dr.all(dr.isfinite(y))\n"
)
_INSTALL_HINT = "install one (Debian 12: apt-get install libllvm19) or point DRJIT_LIBLLVM_PATH at a working libLLVM.so"


class RenderSetupError(RuntimeError):
    """Rendering cannot start on this machine; the message says what to install or set."""


def _version(path: str) -> tuple[int, ...]:
    match = re.search(r"libLLVM(?:-|\.so\.)(\d+)(?:\.(\d+))?", Path(path).name) or re.search(r"llvm-(\d+)", path)
    return tuple(int(g) for g in match.groups() if g) if match else (0,)


def llvm_candidates() -> list[str]:
    """libLLVM files on this machine, newest version first, one per real file."""
    seen, found = set(), []
    for pattern in _SEARCH_PATTERNS:
        for path in glob.glob(pattern):
            real = os.path.realpath(path)
            if real not in seen and os.path.isfile(real):
                seen.add(real)
                found.append(path)
    return sorted(found, key=_version, reverse=True)


def _cache_file() -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "swatchlab" / "libllvm-probe.json"


def probe_llvm(path: str) -> str | None:
    """None when Dr.Jit runs a kernel with this libLLVM, else why not (one line). Cached per file."""
    stat = os.stat(path)
    key = f"{os.path.realpath(path)}:{stat.st_size}:{stat.st_mtime_ns}"
    cache_path = _cache_file()
    try:
        cache = json.loads(cache_path.read_text())
    except (OSError, ValueError):
        cache = {}
    if key in cache:
        return cache[key]
    env = {**os.environ, LLVM_ENV: path}
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=180)
        if result.returncode == 0:
            verdict = None
        else:
            lines = [line for line in (result.stderr + result.stdout).splitlines() if line.strip()]
            reason = next(
                (line for line in lines if "LLVM" in line or "Cannot select" in line), lines[-1] if lines else ""
            )
            verdict = f"exit {result.returncode}: {reason.strip()[:200]}"
    except subprocess.TimeoutExpired:
        verdict = "timed out running a test kernel"
    cache[key] = verdict
    try:
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache_path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cache, indent=1))
        tmp.replace(cache_path)
    except OSError:
        pass  # a cache we cannot write only costs a probe next time
    return verdict


def ensure_llvm() -> str:
    """Set DRJIT_LIBLLVM_PATH to a libLLVM that works (the user's, if set and working); returns it."""
    chosen = os.environ.get(LLVM_ENV)
    if chosen:
        if not os.path.isfile(chosen):
            raise RenderSetupError(f"{LLVM_ENV}={chosen}: no such file; {_INSTALL_HINT}")
        problem = probe_llvm(chosen)
        if problem:
            raise RenderSetupError(f"{LLVM_ENV}={chosen} does not work with Dr.Jit ({problem}); {_INSTALL_HINT}")
        return chosen
    tried = []
    for path in llvm_candidates():
        problem = probe_llvm(path)
        if problem is None:
            os.environ[LLVM_ENV] = path
            return path
        tried.append(f"{path}: {problem}")
    detail = "; ".join(tried) if tried else "no libLLVM found"
    raise RenderSetupError(f"no libLLVM that Dr.Jit's LLVM backend can use ({detail}); {_INSTALL_HINT}")


def load_mitsuba(*, spectral: bool = False):
    """Mitsuba with the variant for this machine set: `cuda_ad_*` where a GPU works, else `llvm_ad_*`.

    SWATCHLAB_VARIANT forces one (e.g. llvm_ad_rgb on a GPU machine, for comparison).
    """
    ensure_llvm()
    import drjit as dr
    import mitsuba as mi

    colour = "spectral" if spectral else "rgb"
    variant = os.environ.get(VARIANT_ENV)
    if not variant:
        variant = f"cuda_ad_{colour}" if dr.has_backend(dr.JitBackend.CUDA) else f"llvm_ad_{colour}"
    if variant not in mi.variants():
        raise RenderSetupError(f"Mitsuba variant {variant!r} is not available (have: {', '.join(mi.variants())})")
    mi.set_variant(variant)
    return mi
