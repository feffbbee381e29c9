"""The shipped network weights (see README.md in this folder, the model card).

The checkpoints are trained by ``scripts/train_release.sh`` from the project's own
configs and data builder, then stripped of optimiser state by ``scripts/export_weights.py``.
"""
from __future__ import annotations

from pathlib import Path

from autorig.errors import InputError

WEIGHTS_DIR = Path(__file__).resolve().parent
CHECKPOINTS = ("jointnet.pt", "rotnet.pt", "skinnet.pt")
#: used when present: FacingNet's facing (autorig/models/facingnet.py). A labelled-sides JointNet, the
#: shipped one, needs it to pick the quarter turn it reads the body in; an unlabelled one's skeleton
#: decoder names the sides by it; RefineNet (autorig/models/refinenet.py) moves each decoded joint;
#: FrontNet (autorig/models/frontnet.py) reads the body at the half turn when FacingNet faced it backwards
OPTIONAL_CHECKPOINTS = ("facingnet.pt", "refinenet.pt", "frontnet.pt")


def default_weights_dir() -> Path:
    """The folder holding jointnet.pt, rotnet.pt and skinnet.pt inside the installed package."""
    return WEIGHTS_DIR


def load_default_weights() -> Path:
    """The shipped weights folder, ready for ``Pipeline(weights=...)``.

    Raises InputError when this install has no (complete) shipped weights.
    """
    missing = [n for n in CHECKPOINTS if not (WEIGHTS_DIR / n).is_file()]
    if missing:
        raise InputError(f"this autorig install lacks shipped weights ({', '.join(missing)}); "
                         "pass --weights DIR with your own jointnet.pt, rotnet.pt and skinnet.pt")
    return WEIGHTS_DIR
