"""Settings of the MuJoCo prototype that the crane spec does not hold.

Each value is a modelling choice of the prototype, not a property of the crane; the defaults are
the ones the cross-check in ``docs/validation.md`` was run with. SI units: s, kg, m, N.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PrototypeOptions:
    """Numerical and modelling settings of the prototype.

    Parameters
    ----------
    timestep
        Largest MuJoCo step [s]; shortened so that output samples fall on steps.
    impedance
        Constant constraint impedance ``d`` of the wheel and guide contacts (``solimp`` with
        ``d0 = dwidth = d``). The static stiffness is calibrated to the spec for any ``d``, but
        MuJoCo's soft constraint adds a mass ``1 / R`` along each contact normal, with
        ``R = (1 - d) / d * diagA``: the heave and pitch modes ring slower than on a spring
        and landing impacts are softer, little for small ``d``, by a third and more for
        ``d >= 0.5`` (``docs/validation.md`` has the measured table). Stable here at 1 ms
        steps down to ``d = 0.02``.
    wheel_mass
        Mass of one running wheel [kg], a solid disc of the wheel radius (taken out of the
        trolley frame, so the trolley's mass, centre of mass and inertia stay the spec's).
    rope_rigidity
        Axial rigidity ``EA`` of all rope falls together [N]; the rope's stiffness is
        ``EA / l``. Default: 4 falls of 28 mm wire rope (277 mm^2 metallic, E = 100 GPa).
    point_payload
        Drop the payload's rotational inertia, keeping its mass and centres of pressure: the
        reduced model's point mass, for cross-checks.
    rope_damping_ratio
        Damping of the payload's bounce on the rope, fraction of critical.
    guide_radius
        Radius of the spheres on the trolley that stand in for the wheel flanges [m].
    rail_half_length
        Half length of the girder rails [m]: longer than any run (the travel range and its
        end buffers are the spec's, and are tendon limits, not rail ends).
    buffer_impedance
        Constant impedance ``d`` of the end buffers' and end stops' limits. Their stiffness
        and damping are calibrated to the spec for any ``d``; the mass ``1 / R`` the limit
        adds in travel is ``d / (1 - d)`` of the carriage's, so small (1%: impact peaks
        0.5% high).
    """

    timestep: float = 1.0e-3
    impedance: float = 0.05
    wheel_mass: float = 250.0
    rope_rigidity: float = 1.1e8
    rope_damping_ratio: float = 0.02
    point_payload: bool = False
    guide_radius: float = 0.03
    rail_half_length: float = 5000.0
    buffer_impedance: float = 0.01

    def __post_init__(self) -> None:
        if not 0.0 < self.timestep <= 0.01:
            raise ValueError(f"timestep must be in (0, 0.01] s, got {self.timestep}")
        for name in ("impedance", "buffer_impedance"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)}")
        for name in ("wheel_mass", "rope_rigidity", "guide_radius", "rail_half_length"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.rope_damping_ratio < 1.0:
            raise ValueError(f"rope_damping_ratio must be in [0, 1), got {self.rope_damping_ratio}")
