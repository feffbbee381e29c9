"""Evaluation: the paper's Table 1 metrics and more, one evaluator for every method.

* :mod:`.metrics` -- pure metric functions (MPJPE, S-EMD, tolerance, IoU/precision/recall,
  RigNet's Chamfer and skinning metrics, unposed-mesh and re-pose errors);
* :mod:`.ik` -- swing-only IK, the RotNet ablation (``ours_ik``);
* :mod:`.runner` -- test samples, the method registry, scoring and output files;
* :mod:`.table` -- the Markdown tables (the paper's rows beside ours);
* :mod:`.plots` -- per-joint error bars and the worst cases (matplotlib, lazily).

``scripts/evaluate.py`` is the command line; ``docs/evaluation.md`` the protocol.
"""
