"""cranesense: real-time operational safety perception for hydropower gantry cranes.

Verdicts are advisory; cranesense is not a certified safety function.
"""

__version__ = "0.1.0"
