"""Reduced-order crane physics: wind, swing, trolley on its rails, integrators."""
