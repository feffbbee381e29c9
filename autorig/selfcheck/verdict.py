"""The verdict on a rig: ``good``, ``check`` or ``failed``, with a 0-1 score, from its checks.

Each rule of the thresholds file reads one check (:class:`autorig.selfcheck.checks.RigChecks`)
and maps it to a sub-score by three knots: ``ok`` -> 1, ``check`` -> 0.5, ``fail`` -> 0.2 (and
0 as far beyond ``fail`` again as ``fail`` lies from ``check``), linear between; ``side``
says whether larger (``above``) or smaller (``below``) values are worse. The rig's score is
its worst sub-score, so a verdict always names the checks that decided it:

* ``good``: score > 0.5 (no check reached its ``check`` knot);
* ``check``: 0.2 < score <= 0.5 (open it before using it);
* ``failed``: score <= 0.2 (some check reached its ``fail`` knot).

The shipped knots (``thresholds.json`` beside this file) were chosen on validation by
``scripts/calibrate_selfcheck.py``, which writes the file and records its own command in it.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

THRESHOLDS_FILE = Path(__file__).with_name("thresholds.json")
VERDICTS = ("good", "check", "failed")
GOOD_ABOVE, CHECK_ABOVE = 0.5, 0.2


@dataclass(frozen=True)
class Rule:
    """One check's knots (see the module docstring)."""

    check: str
    side: str  # "above" | "below": which values are worse
    ok: float
    warn: float
    fail: float

    def score(self, x: float) -> float:
        """Sub-score in [0, 1] of a value of this rule's check (NaN: not measured -> 1)."""
        if not np.isfinite(x):
            return 1.0
        s = 1.0 if self.side == "above" else -1.0
        knots = s * np.array([self.ok, self.warn, self.fail, 2 * self.fail - self.warn])
        return float(np.interp(s * x, knots, [1.0, 0.5, 0.2, 0.0]))


@dataclass
class Verdict:
    """``verdict`` in :data:`VERDICTS`, ``score`` in [0, 1], ``reasons``: the checks at or past
    their ``check`` knot, worst first, as ``"name=value"``."""

    verdict: str
    score: float
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "score": round(float(self.score), 4), "reasons": list(self.reasons)}


def load_rules(path: str | Path | None = None) -> list[Rule]:
    """The rules of a thresholds file (default: the shipped :data:`THRESHOLDS_FILE`)."""
    data = json.loads(Path(path or THRESHOLDS_FILE).read_text())
    rules = [Rule(r["check"], r["side"], float(r["ok"]), float(r["check_at"]), float(r["fail_at"]))
             for r in data["rules"]]
    for r in rules:
        if r.side not in ("above", "below"):
            raise ValueError(f"selfcheck rule {r.check}: side must be above or below, got {r.side!r}")
        ordered = (r.ok < r.warn < r.fail) if r.side == "above" else (r.ok > r.warn > r.fail)
        if not ordered:
            raise ValueError(f"selfcheck rule {r.check}: knots ok, check_at, fail_at out of order")
    return rules


def rules_to_json(rules: list[Rule], meta: dict | None = None) -> str:
    """A thresholds file's text (``meta``: the command, data and figures that chose the knots)."""
    return json.dumps({**(meta or {}), "rules": [
        {"check": r.check, "side": r.side, "ok": r.ok, "check_at": r.warn, "fail_at": r.fail} for r in rules]},
        indent=2) + "\n"


def judge(values: dict[str, float], rules: list[Rule]) -> Verdict:
    """The verdict of one rig's check values (:meth:`RigChecks.values`) under ``rules``."""
    scored = sorted(((r.score(values.get(r.check, float("nan"))), r) for r in rules), key=lambda t: t[0])
    score = scored[0][0] if scored else 1.0
    verdict = "good" if score > GOOD_ABOVE else "check" if score > CHECK_ABOVE else "failed"
    reasons = [f"{r.check}={values[r.check]:.4g}" for s, r in scored if s <= GOOD_ABOVE]
    return Verdict(verdict, score, list(dict.fromkeys(reasons)))
