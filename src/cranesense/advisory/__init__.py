"""Operating advice: the largest drive torques and speed for the current wind and load, and the
operators' two-stage wind alarm.

Advisory only, like the verdicts: cranesense is not a certified safety function.
"""

from cranesense.advisory.advisor import Advice, Advisor
from cranesense.advisory.lookahead import Conditions, LookAhead, LookAheadAdvice
from cranesense.advisory.table import AdviceTable, build_table, table_for
from cranesense.advisory.wind_alarm import WindAlarm, WindAlarmState, load_dependent_factor

__all__ = [
    "Advice",
    "AdviceTable",
    "Advisor",
    "Conditions",
    "LookAhead",
    "LookAheadAdvice",
    "WindAlarm",
    "WindAlarmState",
    "build_table",
    "load_dependent_factor",
    "table_for",
]
