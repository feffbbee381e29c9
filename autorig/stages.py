"""The pipeline's stage outputs between JointNet and the unposing, and the constants the
self-check shares with the pipeline's warnings.

In a module of their own because both :mod:`autorig.pipeline` (which makes them) and
:mod:`autorig.selfcheck.stage` (which re-runs stages on them) need them, and the pipeline
imports the self-check: every import points down.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: SDF at a predicted joint above this plus one voxel (network units: fraction of the
#: largest extent) means the joint lies outside the volume.
OUTSIDE_TOLERANCE = 0.02


@dataclass
class SDFStage:
    """Stage 2: the SDF of the working mesh in the network frame (``sdf``: SDFGrid)."""

    sdf: object
    inside_voxels: int


@dataclass
class Joints:
    """Stage 3: predicted posed joints (22, 3), network frame; ``confidence`` (22,) peak probability.

    ``given``: (22,) bool, the joints fixed by hand (``--joints``; kept exactly), or None;
    ``automatic``: (22, 3) the joints JointNet decoded before the given ones were applied, or None.
    """

    positions: np.ndarray
    confidence: np.ndarray
    given: np.ndarray | None = None
    automatic: np.ndarray | None = None
    #: the test-time views one by one (:class:`ViewReadout`, for the self-check), or None
    readout: object = None


@dataclass
class Rotations:
    """Stage 4: predicted global rotations (22, 3, 3), bind -> posed."""

    global_rot: np.ndarray


@dataclass
class BindSkeleton:
    """Stage 5: the bind (T-pose) skeleton consistent with the posed joints and rotations.

    Attributes:
        bind_joints: (22, 3) network frame, before the ground shift of :class:`Unposed`.
        posed_joints: (22, 3) network frame.
    """

    bind_joints: np.ndarray
    posed_joints: np.ndarray


@dataclass
class BoneDistances:
    """Stage 6: volumetric geodesic distance (W, 26) from working-mesh vertices to each bone."""

    values: np.ndarray


@dataclass
class Weights:
    """Stage 7: skin weights.

    Attributes:
        raw: (W, 22) SkinNet probabilities on the working mesh.
        work: (W, 22) filtered working-mesh weights.
        full: (V, 22) filtered weights on every original vertex (``work`` when not decimated;
            None between :meth:`Pipeline.skin` and :meth:`Pipeline.transfer` otherwise).
    """

    raw: np.ndarray
    work: np.ndarray
    full: np.ndarray | None
