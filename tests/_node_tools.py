"""npm command-line tools for tests that need a real third-party glTF writer or checker.

The packages are installed into a user cache folder outside the repository (the same
one the glTF-Validator test uses) the first time a test asks; a machine without node,
npm or the registry gives None and the test skips.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


def node_cache() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "autorig-tests" / "node"


def npm_bin(package: str, command: str, timeout: float = 400) -> str | None:
    """Path of ``command`` from the npm ``package`` (installed on first use), or None."""
    if shutil.which("node") is None:
        return None
    cache = node_cache()
    exe = cache / "node_modules" / ".bin" / command
    if exe.is_file():
        return str(exe)
    npm = shutil.which("npm")
    if npm is None:
        return None
    cache.mkdir(parents=True, exist_ok=True)
    try:
        subprocess.run([npm, "install", "--prefix", str(cache), "--no-audit", "--no-fund", "--silent", package],
                       check=True, capture_output=True, timeout=timeout)
    except (subprocess.SubprocessError, OSError):
        return None
    return str(exe) if exe.is_file() else None


def gltf_transform() -> str | None:
    """The ``gltf-transform`` CLI (npm ``@gltf-transform/cli``, which bundles
    meshoptimizer's and Draco's own encoders and decoders), or None."""
    return npm_bin("@gltf-transform/cli", "gltf-transform")


def run_gltf_transform(exe: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(f"gltf-transform {' '.join(args)} failed: {proc.stderr.strip()[-500:]}")
    return proc
