"""Shared test fixtures.

``../shared/data`` (real characters and motion) is present on the development and CI
machines but not on a user's; tests that need it take the ``shared_data`` fixture,
which skips cleanly when it is absent. Every other test must not read it, not even through
a config's ``poses.bvh_roots``: builds from the shipped configs take :data:`HERMETIC_POSES`.
"""
from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"

#: Data-config overrides that keep a build off every BVH root (``../shared``, Debian's
#: assimp-testmodels): random-sampler poses only, the same on every machine.
HERMETIC_POSES = ["poses.bvh_roots=[]", "poses.mocap_fraction=0"]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present on this machine")
    return SHARED_DATA


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """configs/data/tiny.yaml with :data:`HERMETIC_POSES`, built once per session; returns the folder."""
    pytest.importorskip("anny")
    from autorig.data.build import build_dataset, load_config

    out = tmp_path_factory.mktemp("tiny_dataset")
    cfg = load_config(REPO_ROOT / "configs" / "data" / "tiny.yaml", HERMETIC_POSES)
    build_dataset(cfg, out, progress=False)
    return out
