"""The self-check: never hand over a broken rig in silence.

* :mod:`autorig.selfcheck.checks` -- cheap measurements of a rig that need no ground truth;
* :mod:`autorig.selfcheck.verdict` -- ``good`` / ``check`` / ``failed`` with a 0-1 score, from
  the calibrated knots in ``thresholds.json``;
* :mod:`autorig.selfcheck.repair` -- skin weights that tear the unposed mesh, re-solved;
* :mod:`autorig.selfcheck.stage` -- the pipeline stage: check, repair, second try.

See docs/selfcheck.md.
"""
