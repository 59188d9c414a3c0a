"""A finding: one claim (a paper's, or a target's) judged against what was measured, as data.

Studies return findings; reports render them (``holds_text``), so that no verdict is decided inside a
sentence being written.
"""

from __future__ import annotations

from dataclasses import dataclass, field

HOLDS_TEXT = {True: "holds", False: "**does not hold**", None: "not measurable"}


@dataclass(frozen=True)
class Finding:
    """One claim judged against what was measured.

    name : what is judged (e.g. the policy, task and leg, or the paper's claim in words).
    target : the threshold, in words.
    measured : the measured quantities by name (units in the names).
    holds : True or False; None where it cannot be measured (``note`` says why).
    note : why it is not measurable, or what else a reader needs; empty otherwise.
    """

    name: str
    target: str
    measured: dict = field(default_factory=dict)
    holds: bool | None = None
    note: str = ""


def holds_text(finding: Finding) -> str:
    """'holds', '**does not hold**' or 'not measurable'."""
    return HOLDS_TEXT[finding.holds]


def measured_text(finding: Finding, formats: dict | None = None) -> str:
    """The finding's measured quantities in words, then its note. ``formats``: key -> (label, format spec,
    unit); other keys are written as ``key = value`` (4 significant digits; pairs as ``a -> b``)."""
    parts = []
    for key, value in finding.measured.items():
        label, fmt, unit = (formats or {}).get(key, (f"{key} =", ".4g", ""))
        if value is None:
            parts.append(f"{label} ?")
        elif isinstance(value, (tuple, list)):
            parts.append(f"{label} {' -> '.join(f'{v:{fmt}}' for v in value)}{unit}")
        else:
            parts.append(f"{label} {value:{fmt}}{unit}")
    return "; ".join(parts + ([finding.note] if finding.note else []))
