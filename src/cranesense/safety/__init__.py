"""Safety verdicts from the criteria of Wang et al. (2025), Table 3.

Verdicts are advisory; cranesense is not a certified safety function.
"""

from cranesense.safety.criteria import assess_frame, assess_run, assess_sample
from cranesense.safety.storm_criteria import Operation, assess_operation
from cranesense.safety.verdict import Assessment, Reason, Verdict, worst

__all__ = [
    "Assessment",
    "Operation",
    "Reason",
    "Verdict",
    "assess_frame",
    "assess_operation",
    "assess_run",
    "assess_sample",
    "worst",
]
