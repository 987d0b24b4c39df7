"""The prototype's MJCF, generated from a crane spec and a scenario (no hand-kept XML).

Bodies (SI units: m, kg, kg*m^2, N, rad): the gantry on a slide along ``y`` carries the girder
rails (on a crane with a portal the gantry is the portal's base, heaving and tilting on four
corner contacts on two ground rails, with the sill beams on it and the legs and girder on two
sway hinges above it, the girder carrying the rails: :func:`_portal`,
:mod:`cranesense.prototype.portal`); the trolley rides on it with six joints (travel ``x``,
lateral slide ``y``, heave ``z``, yaw, pitch, roll: a free body whose travel a brake can hold);
four running wheels, hinged, with sphere collision geoms, rolling without slip (an equality);
the rope as a Cardan joint at the
drum (swing angles ``theta`` about ``-y`` and ``phi`` about ``x``, the reduced model's own
coordinates; a ball joint would let the load spin freely about the rope, which 4 falls of
reeving do not) and a slide along it, its length held by the winch, a position servo whose
stiffness is the rope's ``EA / l`` and which only pulls; the gate and lifting beam as one rigid
body of their real size.

The trolley's joints sit at the wheel-rectangle centre at rail-top level, so that a brake on
the travel joint acts at the rails, where a real brake's force reaches the trolley. Each wheel
runs on its own copy of its rail, lowered by that wheel's settlement (the reduced model's
per-wheel settlement). Flanges are frictionless spheres on the trolley at rail-top level
between two walls beside each rail, with the spec's clearance on either side. Laterally each
wheel gives against the frame on a spring (a quarter of the spec's ``lateral_stiffness``) and
holds on its rail by dry friction, a tendon on the wheel's lateral motion whose limit
``mu_lat N`` is set from the wheel's load as the run goes (:mod:`cranesense.prototype.model`
says why the contacts themselves are frictionless): the reduced model's elastic-then-sliding
lateral friction, wheel by wheel.

Brakes are dry friction on the travel joints (``frictionloss`` of ``trolley_x`` and
``gantry_y``, nearly hard), their limits set as the run goes from the braked wheels' loads
(:mod:`cranesense.prototype.model`). End buffers are limits of fixed tendons: on the trolley the
tendon is the travel of the point at the buffer's height (``x - h pitch``), so that its force
pitches the trolley; a second tendon, limited a stroke further out, is the end stop behind the
solid buffer. Limits push only, as a buffer does.

Every contact is an explicit ``<pair>``: otherwise MuJoCo mixes the two geoms' solver
parameters and takes the larger friction; the portal's corners too. The pairs' and the buffers'
stiffness is calibrated after compiling; the values written here, and the drives' and winch's
gains and the brakes' limits, are placeholders.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from cranesense.physics.simulation import payload_mass
from cranesense.physics.trolley import WHEEL_SIGNS
from cranesense.prototype.options import PrototypeOptions
from cranesense.prototype.portal import PortalLayout, portal_layout, sway_hinges
from cranesense.spec import WHEELS, CraneSpec, Scenario
from cranesense.spec.crane import CORNERS

RAIL_HALF_WIDTH = 0.04
"""Half width of a rail head [m] (the wheel's sphere touches its top face only)."""
RAIL_HALF_HEIGHT = 0.05
WALL_HALF_WIDTH = 0.02
WALL_HALF_HEIGHT = 0.2
"""Flange walls reach well above and below rail-top level: a lifted trolley stays guided."""
LATERAL_RELAXATION = 300.0
"""Rate at which lateral wheel-rail slip below the friction limit dies out [1/s]."""
PIVOT_MASS = 1.0
"""Mass of the massless-in-principle body between the Cardan's two hinges [kg], at the drum
(taken out of the trolley frame)."""
PIVOT_INERTIA = 1.0e-3
MIN_PAYLOAD_MASS = 1.0
"""Floor of the hoisted mass [kg]: a body on joints needs a mass."""
MIN_SIZE = 0.05
"""Floor of a box dimension [m] where the spec gives no area (a point-like body)."""
BRAKE_RELAXATION = 300.0
"""Rate at which a held brake's creep dies out [1/s] (its friction row is nearly hard)."""
STOP_DAMPING_RATIO = 0.05
"""Damping of an end stop behind a solid buffer, fraction of critical for the carriage's mass
(steel on steel; the spec gives the stop's stiffness only)."""
UNLIMITED = 1.0e6
"""Placeholder range of a tendon that is not limited [m]."""

_FREE_JOINTS = (
    "trolley_x",
    "trolley_y",
    "trolley_z",
    "trolley_yaw",
    "trolley_pitch",
    "trolley_roll",
)


@dataclass(frozen=True)
class PayloadGeometry:
    """The hoisted body: gate below, lifting beam on top, seen from its centre of mass.

    ``gate`` and ``beam`` are box sizes ``(x, y, z)`` [m] with centres at heights
    ``gate_z``/``beam_z``; ``cp_x``/``cp_y`` are the heights of the centres of pressure for
    wind along ``x``/``y``; ``inertia`` is the 3x3 tensor about the centre of mass.
    """

    mass: float
    gate: tuple[float, float, float]
    beam: tuple[float, float, float]
    gate_z: float
    beam_z: float
    cp_x: float
    cp_y: float
    inertia: np.ndarray


def _box_inertia(mass: float, size: tuple[float, float, float]) -> np.ndarray:
    a, b, c = size
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def payload_geometry(crane: CraneSpec, scenario: Scenario) -> PayloadGeometry:
    """Sizes, mass properties and centres of pressure of the gate with its lifting beam.

    The spec gives areas, not dimensions: the gate's face (facing ``x``) is taken square and
    its depth from ``area_y``; the beam is taken with a square cross-section (facing ``y``)
    and its length from ``area_x``. An empty beam (``payload.mass == 0``) has no gate, as in
    the reduced model.
    """
    pl, ho = scenario.payload, crane.hoist
    area_gx = crane.gate.area_x if pl.area_x is None else pl.area_x
    area_gy = crane.gate.area_y if pl.area_y is None else pl.area_y
    m_gate = pl.mass
    if m_gate <= 0.0:
        area_gx = area_gy = 0.0
    h_gate = max(math.sqrt(area_gx), MIN_SIZE)
    gate = (max(area_gy / h_gate, MIN_SIZE), h_gate, h_gate)
    h_beam = max(math.sqrt(ho.lifting_beam_area_y), MIN_SIZE)
    beam = (h_beam, max(ho.lifting_beam_area_x / h_beam, MIN_SIZE), h_beam)
    m_beam = ho.lifting_beam_mass
    mass = max(payload_mass(crane, scenario), MIN_PAYLOAD_MASS)
    # centre of mass at the origin, the beam standing on the gate
    rise = 0.5 * (gate[2] + beam[2])
    gate_z = -m_beam * rise / mass
    beam_z = gate_z + rise
    inertia = np.zeros((3, 3))
    for m, size, z in ((m_gate, gate, gate_z), (m_beam, beam, beam_z)):
        if m > 0.0:
            inertia += _box_inertia(m, size) + m * np.diag([z * z, z * z, 0.0])
    if mass > m_gate + m_beam:  # the mass floor: a small sphere at the centre
        inertia += 0.4 * (mass - m_gate - m_beam) * MIN_SIZE**2 * np.eye(3)
    ax = (area_gx, ho.lifting_beam_area_x)
    ay = (area_gy, ho.lifting_beam_area_y)
    cp_x = (ax[0] * gate_z + ax[1] * beam_z) / sum(ax) if sum(ax) > 0 else 0.0
    cp_y = (ay[0] * gate_z + ay[1] * beam_z) / sum(ay) if sum(ay) > 0 else 0.0
    return PayloadGeometry(mass, gate, beam, gate_z, beam_z, cp_x, cp_y, inertia)


@dataclass(frozen=True)
class TrolleyMass:
    """The trolley frame's share of the spec's trolley: mass, centre of mass, inertia."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def wheel_positions(crane: CraneSpec) -> np.ndarray:
    """Wheel centres in the trolley frame (rectangle centre, rail-top level), ``(4, 3)`` [m]."""
    tr = crane.trolley
    xy = WHEEL_SIGNS * np.array([tr.wheelbase / 2.0, tr.rail_gauge / 2.0])
    return np.column_stack([xy, np.full(4, tr.wheel_radius)])


def wheel_inertia(crane: CraneSpec, options: PrototypeOptions) -> np.ndarray:
    """Principal inertia of one wheel, a solid disc, about its centre (axle along ``y``)."""
    mr2 = options.wheel_mass * crane.trolley.wheel_radius**2
    return np.array([0.25 * mr2, 0.5 * mr2, 0.25 * mr2])


def trolley_frame(crane: CraneSpec, options: PrototypeOptions) -> TrolleyMass:
    """The frame body: the spec's trolley less its wheels and the Cardan's pivot.

    The spec's pitch and roll inertias are kept for the whole trolley; its yaw inertia, not in
    the spec, is taken as a uniform box over the wheel rectangle.
    """
    tr = crane.trolley
    com = np.array([tr.cm_offset_x, tr.cm_offset_y, tr.cm_height])
    yaw = tr.mass * (tr.wheelbase**2 + tr.rail_gauge**2) / 12.0
    total = np.diag([tr.inertia_roll, tr.inertia_pitch, yaw])
    drum = np.array([tr.sheave_offset_x, tr.sheave_offset_y, tr.sheave_height])
    parts = [
        (options.wheel_mass, p, np.diag(wheel_inertia(crane, options)))
        for p in wheel_positions(crane)
    ]
    parts.append((PIVOT_MASS, drum, PIVOT_INERTIA * np.eye(3)))
    mass = tr.mass - sum(m for m, _, _ in parts)
    if mass <= 0.1 * tr.mass:
        raise ValueError(
            f"wheels of {options.wheel_mass} kg leave too little of the {tr.mass} kg trolley"
        )
    frame_com = (tr.mass * com - sum(m * p for m, p, _ in parts)) / mass
    inertia = total - mass * _shift(frame_com - com)
    for m, p, own in parts:
        inertia -= own + m * _shift(p - com)
    if np.any(np.linalg.eigvalsh(inertia) <= 0.0):
        raise ValueError("the spec's trolley inertia is smaller than its wheels' share")
    return TrolleyMass(mass, frame_com, inertia)


def _shift(r: np.ndarray) -> np.ndarray:
    """Parallel-axis term ``|r|^2 I - r r^T`` (per unit mass)."""
    return float(r @ r) * np.eye(3) - np.outer(r, r)


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(np.asarray(values, dtype=float)))


def _full(inertia: np.ndarray) -> str:
    i = inertia
    return _fmt([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def _sub(parent: ET.Element, tag: str, **attrs: object) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def generate_mjcf(
    crane: CraneSpec, scenario: Scenario, options: PrototypeOptions | None = None
) -> str:
    """The MJCF text of one (crane, scenario) pair; compile with ``MjModel.from_xml_string``.

    Models of any two scenarios on one crane have the same sizes, so that a batch can run
    them together with ``mujoco.rollout``.
    """
    opt = options if options is not None else PrototypeOptions()
    tr, wh, ga = crane.trolley, crane.wheels, crane.gantry
    g = crane.environment.gravity
    pg = payload_geometry(crane, scenario)
    frame = trolley_frame(crane, opt)
    wheels = wheel_positions(crane)
    settle = [scenario.track.of(w) for w in WHEELS]
    length = opt.rail_half_length

    root = ET.Element("mujoco", model=f"cranesense-{crane.name}")
    _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    option = _sub(
        root,
        "option",
        timestep=opt.timestep,
        gravity=_fmt([0.0, 0.0, -g]),
        integrator="implicitfast",
        solver="Newton",
        iterations=100,
        tolerance=1e-10,
        ls_iterations=50,
    )
    _sub(option, "flag", energy="disable")
    _sub(root, "size", memory="2M")
    default = _sub(root, "default")
    _sub(default, "geom", contype=0, conaffinity=0, rgba="0.6 0.6 0.65 1")

    # dry friction of a brake: nearly hard below its limit (creep relaxes at BRAKE_RELAXATION)
    brake = {
        "solimpfriction": "0.9999 0.9999 0.001 0.5 2",
        "solreffriction": _fmt([-1.0, -BRAKE_RELAXATION * 0.9999]),
    }
    world = _sub(root, "worldbody")
    gantry = _sub(world, "body", name="gantry")
    _sub(
        gantry,
        "joint",
        name="gantry_y",
        type="slide",
        axis="0 1 0",
        # rolling resistance and, braked, the brakes, clamps and storm pin: set per chunk
        frictionloss=ga.rolling_resistance * g * (ga.mass + tr.mass + pg.mass),
        **brake,
    )
    if ga.has_portal:
        rails = _portal(world, gantry, crane, opt)
    else:
        _sub(gantry, "inertial", pos="0 0 0", mass=ga.mass, diaginertia=_fmt([ga.mass] * 3))
        rails = gantry
    half_gauge = tr.rail_gauge / 2.0
    for side, y in (("L", half_gauge), ("R", -half_gauge)):
        gap = opt.guide_radius + wh.flange_clearance + WALL_HALF_WIDTH
        for name, dy in (("in", -gap), ("out", gap)):
            _sub(
                rails,
                "geom",
                name=f"wall_{side}_{name}",
                type="box",
                size=_fmt([length, WALL_HALF_WIDTH, WALL_HALF_HEIGHT]),
                pos=_fmt([0.0, y + np.sign(y) * dy, 0.0]),
                rgba="0.4 0.4 0.4 0.3",
            )
    for i, w in enumerate(WHEELS):
        _sub(
            rails,
            "geom",
            name=f"rail_{w}",
            type="box",
            size=_fmt([length, RAIL_HALF_WIDTH, RAIL_HALF_HEIGHT]),
            pos=_fmt([0.0, wheels[i, 1], -settle[i] - RAIL_HALF_HEIGHT]),
        )

    trolley = _sub(rails, "body", name="trolley")
    for name, kind, axis in zip(
        _FREE_JOINTS,
        ("slide", "slide", "slide", "hinge", "hinge", "hinge"),
        ("1 0 0", "0 1 0", "0 0 1", "0 0 1", "0 -1 0", "1 0 0"),
        strict=True,
    ):
        extra = brake if name == "trolley_x" else {}
        _sub(trolley, "joint", name=name, type=kind, axis=axis, pos="0 0 0", **extra)
    _sub(
        trolley, "inertial", pos=_fmt(frame.com), mass=frame.mass, fullinertia=_full(frame.inertia)
    )
    _sub(
        trolley,
        "geom",
        name="frame",
        type="box",
        pos=_fmt([0.0, 0.0, tr.cm_height]),
        size=_fmt([tr.wheelbase / 2.0, half_gauge, tr.cm_height / 2.0]),
        rgba="0.9 0.6 0.1 0.5",
    )
    com = [tr.cm_offset_x, tr.cm_offset_y, tr.cm_height]
    drum = [tr.sheave_offset_x, tr.sheave_offset_y, tr.sheave_height]
    sites = {
        "trolley_origin": [0.0, 0.0, 0.0],
        "trolley_com": com,
        "frame_com": frame.com,
        "trolley_cp": [tr.cm_offset_x, tr.cm_offset_y, tr.cp_height],
        "drum": drum,
    }
    for name, pos in sites.items():
        _sub(trolley, "site", name=name, pos=_fmt(pos), size="0.05")
    inertia = wheel_inertia(crane, opt)
    lateral_damping = 2.0 * wh.damping_ratio * math.sqrt(wh.lateral_stiffness * tr.mass)
    for i, w in enumerate(WHEELS):
        _sub(
            trolley,
            "geom",
            name=f"guide_{w}",
            type="sphere",
            size=opt.guide_radius,
            pos=_fmt([wheels[i, 0], wheels[i, 1], 0.0]),
            rgba="0.8 0.1 0.1 1",
        )
        body = _sub(trolley, "body", name=f"wheel_{w}", pos=_fmt(wheels[i]))
        # the wheel's lateral give against the frame (axle, end carriage): a quarter of the
        # spec's lateral stiffness and the reduced model's damping
        _sub(
            body,
            "joint",
            name=f"wheel_{w}_lateral",
            type="slide",
            axis="0 1 0",
            stiffness=wh.lateral_stiffness / 4.0,
            damping=lateral_damping / 4.0,
        )
        _sub(body, "joint", name=f"wheel_{w}", type="hinge", axis="0 1 0")
        _sub(body, "inertial", pos="0 0 0", mass=opt.wheel_mass, diaginertia=_fmt(inertia))
        _sub(
            body,
            "geom",
            name=f"wheel_{w}",
            type="sphere",
            size=tr.wheel_radius,
            rgba="0.2 0.2 0.2 1",
        )
        _sub(body, "site", name=f"wheel_{w}", pos="0 0 0", size="0.05")

    pivot = _sub(trolley, "body", name="rope", pos=_fmt(drum))
    _sub(pivot, "joint", name="swing_theta", type="hinge", axis="0 -1 0")
    _sub(pivot, "joint", name="swing_phi", type="hinge", axis="1 0 0")
    _sub(pivot, "inertial", pos="0 0 0", mass=PIVOT_MASS, diaginertia=_fmt([PIVOT_INERTIA] * 3))
    load = _sub(pivot, "body", name="payload", pos=_fmt([0.0, 0.0, -scenario.payload.rope_length]))
    _sub(load, "joint", name="rope_length", type="slide", axis="0 0 -1")
    inertia = pg.inertia if not opt.point_payload else np.eye(3) * 1e-6 * pg.mass
    _sub(load, "inertial", pos="0 0 0", mass=pg.mass, fullinertia=_full(inertia))
    _sub(
        load,
        "geom",
        name="gate",
        type="box",
        size=_fmt(np.array(pg.gate) / 2.0),
        pos=_fmt([0.0, 0.0, pg.gate_z]),
        rgba="0.2 0.4 0.8 0.8",
    )
    _sub(
        load,
        "geom",
        name="beam",
        type="box",
        size=_fmt(np.array(pg.beam) / 2.0),
        pos=_fmt([0.0, 0.0, pg.beam_z]),
        rgba="0.8 0.8 0.2 1",
    )
    for name, z in (("payload_com", 0.0), ("payload_cp_x", pg.cp_x), ("payload_cp_y", pg.cp_y)):
        _sub(load, "site", name=name, pos=_fmt([0.0, 0.0, z]), size="0.1")

    contact = _sub(root, "contact")
    solimp = _fmt([opt.impedance, opt.impedance, 0.001, 0.5, 2.0])
    for w in WHEELS:
        # frictionless: rolling is an equality, lateral friction a joint constraint (module notes)
        _sub(
            contact,
            "pair",
            name=f"rail_{w}",
            geom1=f"wheel_{w}",
            geom2=f"rail_{w}",
            condim=1,
            solref="-1 -1",
            solimp=solimp,
        )
        side = w[1]
        for name in ("in", "out"):
            _sub(
                contact,
                "pair",
                name=f"flange_{w}_{name}",
                geom1=f"guide_{w}",
                geom2=f"wall_{side}_{name}",
                condim=1,
                solref="-1 -1",
                solimp=solimp,
            )

    if ga.has_portal:
        for c in CORNERS:
            # frictionless: travel along the rails is the gantry_y joint with its brakes, and
            # the flanged wheels hold the bogies across them (no x joint)
            _sub(
                contact,
                "pair",
                name=f"corner_{c}",
                geom1=f"bogie_{c}",
                geom2=f"ground_rail_{c[0]}",
                condim=1,
                solref="-1 -1",
                solimp=solimp,
            )

    tendon = _sub(root, "tendon")
    for i, w in enumerate(WHEELS):
        # the wheel's lateral motion on its rail: dry friction, its limit mu_lat * N set as the
        # run goes; nearly hard below it (slip relaxes at LATERAL_RELAXATION)
        grip = _sub(
            tendon,
            "fixed",
            name=f"grip_{w}",
            frictionloss=1.0,
            solimpfriction="0.9999 0.9999 0.001 0.5 2",
            solreffriction=_fmt([-1.0, -LATERAL_RELAXATION * 0.9999]),
        )
        _sub(grip, "joint", joint="trolley_y", coef=1.0)
        _sub(grip, "joint", joint="trolley_yaw", coef=wheels[i, 0])
        _sub(grip, "joint", joint=f"wheel_{w}_lateral", coef=1.0)

    _buffers(tendon, crane, opt)

    equality = _sub(root, "equality")
    eq = {"solref": "0.004 1", "solimp": "0.95 0.99 0.001 0.5 2"}
    x0 = scenario.trolley.position0
    for w in WHEELS:
        # rolling without slip: wheel angle = (x - x0) / r
        _sub(
            equality,
            "joint",
            name=f"roll_{w}",
            joint1=f"wheel_{w}",
            joint2="trolley_x",
            polycoef=_fmt([-x0 / tr.wheel_radius, 1.0 / tr.wheel_radius, 0, 0, 0]),
            **eq,
        )

    actuator = _sub(root, "actuator")
    for w in WHEELS:
        if w in tr.driven_wheels:
            _sub(
                actuator,
                "velocity",
                name=f"drive_{w}",
                joint=f"wheel_{w}",
                kv=1.0,
                forcerange="-1 1",
            )
    _sub(actuator, "velocity", name="gantry_drive", joint="gantry_y", kv=1.0, forcerange="-1 1")
    _sub(
        actuator,
        "position",
        name="winch",
        joint="rope_length",
        kp=1.0,
        kv=0.0,
        forcerange=_fmt([-1e12, 0.0]),
    )

    sensor = _sub(root, "sensor")
    for w in WHEELS:
        _sub(
            sensor,
            "contact",
            name=f"load_{w}",
            geom1=f"wheel_{w}",
            geom2=f"rail_{w}",
            data="force",
            reduce="netforce",
        )
    # what the trolley does on its rails is measured in the frame of the body carrying them
    # (the girder, which sways and tilts with the portal)
    on_rails = {"reftype": "xbody", "refname": rails.get("name")}
    for w in WHEELS:
        _sub(sensor, "framepos", name=f"wheel_pos_{w}", objtype="site", objname=f"wheel_{w}")
    for w in WHEELS:
        _sub(
            sensor,
            "framepos",
            name=f"wheel_on_rails_{w}",
            objtype="site",
            objname=f"wheel_{w}",
            **on_rails,
        )
    for w in WHEELS:
        _sub(
            sensor,
            "framelinvel",
            name=f"wheel_vel_{w}",
            objtype="site",
            objname=f"wheel_{w}",
            **on_rails,
        )
    _sub(
        sensor,
        "framepos",
        name="trolley_com_pos",
        objtype="site",
        objname="trolley_com",
        **on_rails,
    )
    probes = (
        ("trolley_origin", "acc"),
        ("frame_com", "pos"),
        ("trolley_cp", "pos"),
        ("trolley_cp", "vel"),
        ("drum", "pos"),
        ("drum", "vel"),
        ("payload_com", "pos"),
        ("payload_com", "vel"),
        ("payload_cp_x", "pos"),
        ("payload_cp_x", "vel"),
        ("payload_cp_y", "pos"),
        ("payload_cp_y", "vel"),
    )
    kinds = {"pos": "framepos", "vel": "framelinvel", "acc": "framelinacc"}
    for site, kind in probes:
        _sub(sensor, kinds[kind], name=f"{site}_{kind}", objtype="site", objname=site)
    _sub(sensor, "jointvel", name="gantry_vel", joint="gantry_y")
    _sub(sensor, "jointvel", name="trolley_vel", joint="trolley_x")
    for carriage in ("trolley", "gantry"):
        _sub(sensor, "tendonpos", name=f"{carriage}_buffer_pos", tendon=f"{carriage}_buffer")
        for part in ("buffer", "stop"):
            name = f"{carriage}_{part}"
            _sub(sensor, "tendonlimitfrc", name=f"{name}_force", tendon=name)
    _sub(sensor, "actuatorfrc", name="winch_force", actuator="winch")
    if ga.has_portal:
        for c in CORNERS:
            _sub(
                sensor,
                "contact",
                name=f"corner_load_{c}",
                geom1=f"bogie_{c}",
                geom2=f"ground_rail_{c[0]}",
                data="force",
                reduce="netforce",
            )
        for c in CORNERS:
            _sub(sensor, "framepos", name=f"bogie_pos_{c}", objtype="site", objname=f"bogie_{c}")
        # the girder's sway: its rail-top centre in the base's frame
        _sub(
            sensor,
            "framepos",
            name="girder_sway",
            objtype="site",
            objname="girder_origin",
            reftype="xbody",
            refname="gantry",
        )
        _sub(sensor, "subtreecom", name="crane_com", body="gantry")
        for site in ("portal_cp_x", "portal_cp_y", "leg_A_com"):
            _sub(sensor, "framepos", name=f"{site}_pos", objtype="site", objname=site)
        for site in ("portal_cp_x", "portal_cp_y"):
            _sub(sensor, "framelinvel", name=f"{site}_vel", objtype="site", objname=site)
    for w in tr.driven_wheels:
        _sub(sensor, "actuatorfrc", name=f"drive_{w}_torque", actuator=f"drive_{w}")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def _box(parent: ET.Element, part_name: str, layout: PortalLayout, origin: np.ndarray) -> None:
    """A member of the portal as a body welded to ``parent`` (whose frame is at ``origin``)."""
    part = layout.parts[part_name]
    body = _sub(parent, "body", name=part_name, pos=_fmt(part.pos - origin))
    _sub(body, "inertial", pos="0 0 0", mass=part.mass, diaginertia=_fmt(part.inertia))
    _sub(body, "geom", name=part_name, type="box", size=_fmt(part.size / 2.0), rgba=PORTAL_RGBA)


PORTAL_RGBA = "0.35 0.55 0.35 0.4"


def _portal(
    world: ET.Element, gantry: ET.Element, crane: CraneSpec, opt: PrototypeOptions
) -> ET.Element:
    """The portal under the girder rails: ground rails, base, sills, legs, girder.

    The base (``gantry``, already on its travel joint) heaves and tilts on four corner
    contacts, its bogies, frictionless spheres of the travel wheels' radius on the two ground
    rails (explicit pairs, calibrated to ``corner_stiffness`` after compiling). Legs and girder
    turn on the sway hinges at the sill tops (:mod:`cranesense.prototype.portal`). Returns the
    girder, whose frame is at the rail-top centre, the girder rails' level.
    """
    ga = crane.gantry
    lay = portal_layout(crane)
    hinges = sway_hinges(crane, lay)
    length = opt.rail_half_length
    for rail, sx in (("A", -1.0), ("B", 1.0)):
        _sub(
            world,
            "geom",
            name=f"ground_rail_{rail}",
            type="box",
            size=_fmt([RAIL_HALF_WIDTH * 2.0, length, RAIL_HALF_HEIGHT]),
            pos=_fmt([sx * ga.span / 2.0, 0.0, -RAIL_HALF_HEIGHT]),
        )
    # heave and the two tilts, about the corners' centre at ground-rail level: tilt_x turns
    # the top towards +x (about +y), tilt_y towards +y (about -x)
    for name, kind, axis in (
        ("gantry_z", "slide", "0 0 1"),
        ("gantry_tilt_x", "hinge", "0 1 0"),
        ("gantry_tilt_y", "hinge", "-1 0 0"),
    ):
        _sub(gantry, "joint", name=name, type=kind, axis=axis, pos="0 0 0")
    bogies = [lay.parts[f"bogie_{c}"] for c in CORNERS]
    mass = sum(b.mass for b in bogies)
    com = sum(b.mass * b.pos for b in bogies) / mass
    inertia = sum(np.diag(b.inertia) + b.mass * _shift(b.pos - com) for b in bogies)
    _sub(gantry, "inertial", pos=_fmt(com), mass=mass, fullinertia=_full(inertia))
    for c, bogie in zip(CORNERS, bogies, strict=True):
        _sub(gantry, "geom", name=f"bogie_{c}", type="sphere", size=lay.bogie_radius,
             pos=_fmt(bogie.pos), rgba="0.2 0.2 0.2 1")  # fmt: skip
        _sub(gantry, "site", name=f"bogie_{c}", pos=_fmt(bogie.pos), size="0.1")
    zero = np.zeros(3)
    for rail in ("A", "B"):
        _box(gantry, f"sill_{rail}", lay, zero)
    hinge = np.array([0.0, 0.0, lay.hinge_height])
    leg = lay.parts["leg_A"]
    frame = _sub(gantry, "body", name="leg_A", pos=_fmt(hinge))
    for name, axis in (("gantry_sway_x", "0 1 0"), ("gantry_sway_y", "-1 0 0")):
        h = hinges[name[-1]]
        _sub(frame, "joint", name=name, type="hinge", axis=axis, pos="0 0 0",
             stiffness=h.stiffness, damping=h.damping)  # fmt: skip
    _sub(frame, "inertial", pos=_fmt(leg.pos - hinge), mass=leg.mass, diaginertia=_fmt(leg.inertia))
    _sub(frame, "geom", name="leg_A", type="box", size=_fmt(leg.size / 2.0),
         pos=_fmt(leg.pos - hinge), rgba=PORTAL_RGBA)  # fmt: skip
    _sub(frame, "site", name="leg_A_com", pos=_fmt(leg.pos - hinge), size="0.1")
    for site, height in (("portal_cp_x", ga.cp_height_x), ("portal_cp_y", ga.cp_height_y)):
        _sub(frame, "site", name=site, pos=_fmt([0.0, 0.0, height - lay.hinge_height]), size="0.1")
    _box(frame, "leg_B", lay, hinge)
    girder = lay.parts["girder"]
    rails = _sub(frame, "body", name="girder", pos=_fmt([0.0, 0.0, lay.rail_height - hinge[2]]))
    top = np.array([0.0, 0.0, lay.rail_height])
    _sub(rails, "inertial", pos=_fmt(girder.pos - top), mass=girder.mass,
         diaginertia=_fmt(girder.inertia))  # fmt: skip
    _sub(rails, "geom", name="girder", type="box", size=_fmt(girder.size / 2.0),
         pos=_fmt(girder.pos - top), rgba=PORTAL_RGBA)  # fmt: skip
    _sub(rails, "site", name="girder_origin", pos="0 0 0", size="0.1")
    return rails


def _buffers(tendon: ET.Element, crane: CraneSpec, opt: PrototypeOptions) -> None:
    """End buffers and end stops as limited fixed tendons, two per carriage.

    ``<carriage>_buffer`` is limited at the travel range (the buffers' faces), ``<carriage>_stop``
    a stroke further out. The trolley's tendons are the travel of the point at the buffer's
    height, ``x - h pitch`` (pitch turns about ``-y``): their force acts there; so are the
    portal's, ``y + h tilt_y``. Stiffness and
    damping are placeholders, calibrated after compiling
    (:meth:`~cranesense.prototype.model.PrototypeModel`); the stop's damping is
    :data:`STOP_DAMPING_RATIO` of critical.
    """
    tr, ga = crane.trolley, crane.gantry
    solimp = _fmt([opt.buffer_impedance, opt.buffer_impedance, 0.001, 0.5, 2.0])
    # (joint, coefficient, whether it tilts: then times the buffer's height); the trolley's
    # pitch turns about -y, the portal's tilt_y about -x
    gantry_joints = [("gantry_y", 1.0, False)]
    if ga.has_portal:
        gantry_joints.append(("gantry_tilt_y", 1.0, True))
    for carriage, spec, joints in (
        ("trolley", tr, (("trolley_x", 1.0, False), ("trolley_pitch", -1.0, True))),
        ("gantry", ga, tuple(gantry_joints)),
    ):
        buf, travel = spec.buffer, spec.travel_range
        stroke = 0.0 if buf is None else buf.stroke
        height = 0.0 if buf is None else buf.height
        for part, extra in (("buffer", 0.0), ("stop", stroke)):
            limited = travel is not None and (part == "stop" or buf is not None)
            lo, hi = (-UNLIMITED, UNLIMITED) if travel is None else travel
            element = _sub(
                tendon,
                "fixed",
                name=f"{carriage}_{part}",
                limited=str(limited).lower(),
                range=_fmt([lo - extra, hi + extra]),
                solimplimit=solimp,
                solreflimit="-1 -1",
            )
            for joint, coef, tilts in joints:
                _sub(element, "joint", joint=joint, coef=coef * (height if tilts else 1.0))
