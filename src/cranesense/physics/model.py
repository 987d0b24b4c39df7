"""The reduced-order crane model: the state, its parameters and the right-hand side.

One scenario is a parameter row ``P`` (``NPARAM`` floats), an input table ``U`` sampled on a
uniform grid (drive torques, hoist speed and its rate, gusty wind speed) and a state vector
(``NSTATE`` floats). ``evaluate`` gives the state derivative and, on request, the output
channels. SI units throughout: m, s, kg, N, N*m, rad.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cranesense.physics.carriage import PIN_SHEAR_TIME, brake_forces, buffer_force
from cranesense.physics.portal import corner_load, portal_accelerations, stability_margin
from cranesense.physics.swing import (
    CUBIC,
    carriage_inertia_dir,
    load_velocity_trig,
    rope_direction_trig,
    swing_accelerations_trig,
    swing_trig,
)
from cranesense.physics.trolley import contact_load, dahl_rate, flange_force

# state; PIN: 1 while the storm pin holds, falling to 0 as it shears
X, XD, Y, YD, TH, THD, PH, PHD, L, W, WD, PITCH, PITCHD, ROLL, ROLLD, S, SD, FLAT, PIN = range(19)
# the portal (physics/portal.py): base heave and tilts, girder sway
GW, GWD, GTX, GTXD, GTY, GTYD, GUX, GUXD, GUY, GUYD = range(19, 29)
NSTATE = 29

# inputs on the grid
U_TROLLEY_TORQUE, U_GANTRY_TORQUE, U_HOIST_SPEED, U_HOIST_ACCEL, U_WIND = range(5)
NINPUT = 5

# parameters
(
    M_T,
    M_G,
    M_P,
    GRAV,
    I_PITCH,
    I_ROLL,
    HC,
    XS_REL,
    YS_REL,
    HS_REL,
    HCP_REL,
    R_W,
    ADH,
    CRR,
    MU_LAT,
    K_LAT,
    C_LAT,
    K_W,
    C_W,
    CLR,
    K_F,
    C_F,
    R_G,
    ADH_G,
    DRV_FRAC_G,
    CRR_G,
    HALF_RHO,
    CA_TX,
    CA_TY,
    CA_PX,
    CA_PY,
    CA_GY,
    WCOS,
    WSIN,
    WFACTOR,
    BRAKE_T,
    BRAKE_G,
    VARIANT,
    L_MIN,
    TORQUE_ARM,
    N_DRIVEN,
    V_EPS,
    V_MAX,
    V_MAX_G,
) = range(44)
WX0 = 44  # 4 wheel x offsets from the CoM
WY0 = 48  # 4 wheel y offsets
SETTLE0 = 52  # 4 rail settlements
DRIVEN0 = 56  # 4 driven-wheel flags
KINV0 = 60  # 3x3 bilateral compliance, row major
# brakes: the trolley's static and kinetic friction coefficients (times its braked wheels'
# loads), the gantry's holding and sliding forces (brakes and clamps), the storm pin's force,
# travel ranges, end buffers and end stops
(
    MU_HOLD_T,
    MU_SLIDE_T,
    HOLD_G,
    SLIDE_G,
    PIN_F,
    X_LO,
    X_HI,
    KB_T,
    CB_T,
    STROKE_T,
    KS_T,
    CS_T,
    HB_REL,
    Y_LO,
    Y_HI,
    KB_G,
    CB_G,
    STROKE_G,
    KS_G,
    CS_G,
) = range(69, 89)
BRAKED0 = 89  # 4 braked-wheel flags
# the portal: flag (0: the crane file has none), corner levers, corner support, rocking
# inertias, girder height, sway modes, the wind on the structure (drag area along x, share of
# each axis's resultant on the girder lump, speed factors at the centres of pressure), the
# gantry buffer's height
(
    PORTAL,
    HALF_SPAN,
    HALF_BASE,
    K_C,
    C_C,
    I_GX,
    I_GY,
    H_RAIL,
    K_SX,
    C_SX,
    K_SY,
    C_SY,
    M_SW,
    SHARE_GX,
    SHARE_GY,
    CA_GX,
    WF_GX,
    WF_GY,
    HB_G,
) = range(93, 112)
NPARAM = 112

CHANNELS: tuple[str, ...] = (
    "time",
    "trolley_x",
    "trolley_speed",
    "gantry_y",
    "gantry_speed",
    "theta",
    "phi",
    "theta_rate",
    "phi_rate",
    "rope_length",
    "rope_tension",
    "wheel_load_FL",
    "wheel_load_FR",
    "wheel_load_RL",
    "wheel_load_RR",
    "lateral_offset",
    "vertical_lift",
    "wind_speed",
    "trolley_torque",
    "gantry_torque",
    "hoist_speed",
    "hoist_torque",
    "rail_gap_FL",
    "rail_gap_FR",
    "rail_gap_RL",
    "rail_gap_RR",
    "pitch",
    "roll",
    "trolley_accel",
    "buffer_force_trolley",
    "buffer_stroke_trolley",
    "buffer_force_gantry",
    "buffer_stroke_gantry",
    "brake_force_trolley",
    "brake_force_gantry",
    "storm_pin",
    "gantry_load_A1",
    "gantry_load_A2",
    "gantry_load_B1",
    "gantry_load_B2",
    "gantry_lift_A1",
    "gantry_lift_A2",
    "gantry_lift_B1",
    "gantry_lift_B2",
    "gantry_tilt_x",
    "gantry_tilt_y",
    "gantry_sway_x",
    "gantry_sway_y",
    "stability_margin",
)
"""Output channels, in the order ``evaluate`` writes them (the portal's NaN without one)."""
NCHANNEL = len(CHANNELS)
_CH_LOAD = CHANNELS.index("wheel_load_FL")
_CH_GAP = CHANNELS.index("rail_gap_FL")
PORTAL_CHANNELS: tuple[str, ...] = CHANNELS[CHANNELS.index("gantry_load_A1") :]
"""The portal's channels (NaN for a crane without a portal)."""
_CH_CORNER = CHANNELS.index("gantry_load_A1")
_CH_LIFT = CHANNELS.index("gantry_lift_A1")
_CH_PORTAL = CHANNELS.index("gantry_tilt_x")


@njit(cache=True, inline="always")
def _grid(n_in: int, t: float, dt_in: float) -> tuple[int, int, float]:
    """Indices of the input samples around ``t`` in a table of ``n_in`` and the weight of the
    second (both the table's end where ``t`` lies outside it)."""
    pos = t / dt_in
    last = n_in - 1
    if pos <= 0.0:
        return 0, 0, -1.0
    k = int(pos)
    if k >= last:
        return last, last, -1.0
    return k, k + 1, pos - k


@njit(cache=True, inline="always")
def _lerp(before: float, after: float, frac: float) -> float:
    """Linear interpolation; a negative ``frac`` (outside the table) takes ``before``."""
    if frac < 0.0:
        return before
    return before * (1.0 - frac) + after * frac


@njit(cache=True, inline="always")
def _drag(half_rho_ca: float, relative_speed: float) -> float:
    return half_rho_ca * relative_speed * abs(relative_speed)


@njit(cache=True, inline="always")
def _girder_force(
    share: float, structure_wind: float, trolley_wind: float, rope_pull: float, inertia: float
) -> float:
    """Horizontal force on the portal's girder lump along one axis apart from the frame's own:
    its share of the wind on the structure, the trolley's wind and the rope's pull, less the
    inertia the base's or the trolley's acceleration asks (physics/portal.py) [N]."""
    return share * structure_wind + trolley_wind + rope_pull - inertia


@njit(cache=True, inline="always")
def drive_torque(command: float, speed: float, max_speed: float) -> float:
    """Torque a travel drive delivers: the command up to the rated speed, then a speed hold.

    Beyond ``max_speed`` the inverter takes torque back (full command at 2% overspeed) and
    brakes if the wind pushes harder, never exceeding the commanded magnitude.
    """
    over = speed - min(max(speed, -max_speed), max_speed)
    size = abs(command)
    return min(max(command - size * over / (0.02 * max_speed), -size), size)


@njit(cache=True)
def evaluate(
    t: float,
    s: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    dt_in: float,
    ds: np.ndarray,
    ch: np.ndarray,
    with_channels: bool,
) -> None:
    """State derivative ``ds`` at time ``t``; output channels into ``ch`` if asked."""
    evaluate_into(t, s, p, u, dt_in, ds, ch, with_channels, np.empty(4))


# Without numba's reference counting (_nrt=False): the function creates no array and keeps
# none of its arguments, and the counts' atomic increments on entry and exit took a third of
# an integration's time. Arrays created in it would fail to compile, not misbehave.
@njit(cache=True, _nrt=False)
def evaluate_into(
    t: float,
    s: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    dt_in: float,
    ds: np.ndarray,
    ch: np.ndarray,
    with_channels: bool,
    loads: np.ndarray,
) -> None:
    """:func:`evaluate` with room for the four wheel loads from the caller, so that an
    integrator's inner loop allocates nothing."""
    g = p[GRAV]
    m_t = p[M_T]
    m_p = p[M_P]
    variant = int(p[VARIANT])

    braked_t = p[BRAKE_T] > 0.0
    braked_g = p[BRAKE_G] > 0.0
    k0, k1, frac = _grid(u.shape[1], t, dt_in)
    # a braked carriage is not driven
    torque = 0.0
    if not braked_t:
        command = _lerp(u[U_TROLLEY_TORQUE, k0], u[U_TROLLEY_TORQUE, k1], frac)
        torque = drive_torque(command, s[XD], p[V_MAX])
    gantry_torque = 0.0
    if not braked_g:
        command = _lerp(u[U_GANTRY_TORQUE, k0], u[U_GANTRY_TORQUE, k1], frac)
        gantry_torque = drive_torque(command, s[YD], p[V_MAX_G])
    l = s[L]
    l_d = _lerp(u[U_HOIST_SPEED, k0], u[U_HOIST_SPEED, k1], frac)
    l_dd = _lerp(u[U_HOIST_ACCEL, k0], u[U_HOIST_ACCEL, k1], frac)
    if l <= p[L_MIN] and l_d < 0.0:
        # the load is at the sheave: the hoist stops
        l_d = 0.0
        l_dd = 0.0
    wind_ref = _lerp(u[U_WIND, k0], u[U_WIND, k1], frac)
    wind = wind_ref * p[WFACTOR]
    wx = wind * p[WCOS]
    wy = wind * p[WSIN]
    # the swing angles' sines and cosines, once: exact for the load's velocity, and as the
    # swing variant takes them for the rope's direction and the swing equations
    th, ph = s[TH], s[PH]
    sin_th, cos_th, sin_ph, cos_ph = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
    if variant == CUBIC:
        s_th, c_th, s_ph, c_ph = swing_trig(th, ph, variant)
    else:
        s_th, c_th, s_ph, c_ph = sin_th, cos_th, sin_ph, cos_ph

    # wheel-rail contacts
    sum_n = 0.0
    sum_braked = 0.0
    traction = 0.0
    per_wheel_drive = torque / (p[N_DRIVEN] * p[R_W]) if p[N_DRIVEN] > 0 else 0.0
    for i in range(4):
        zi = s[W] + p[WX0 + i] * s[PITCH] + p[WY0 + i] * s[ROLL]
        zi_d = s[WD] + p[WX0 + i] * s[PITCHD] + p[WY0 + i] * s[ROLLD]
        n = contact_load(-zi - p[SETTLE0 + i], -zi_d, p[K_W], p[C_W])
        loads[i] = n
        sum_n += n
        if p[BRAKED0 + i] > 0.0:
            sum_braked += n
        if p[DRIVEN0 + i] > 0.0:
            limit = p[ADH] * n
            traction += min(max(per_wheel_drive, -limit), limit)
        if with_channels:
            ch[_CH_GAP + i] = zi + p[SETTLE0 + i]
    rolling = -p[CRR] * sum_n * math.tanh(s[XD] / p[V_EPS])

    # wind on trolley, load and gantry, relative to each body
    f_tx = _drag(p[HALF_RHO] * p[CA_TX], wx - s[XD])
    f_ty = _drag(p[HALF_RHO] * p[CA_TY], wy - s[YD])
    vpx, vpy, _ = load_velocity_trig(
        s[XD], s[YD], sin_th, cos_th, s[THD], sin_ph, cos_ph, s[PHD], l, l_d
    )
    f_px = _drag(p[HALF_RHO] * p[CA_PX], wx - vpx)
    f_py = _drag(p[HALF_RHO] * p[CA_PY], wy - vpy)
    f_gy = _drag(p[HALF_RHO] * p[CA_GY], wind_ref * p[WF_GY] * p[WSIN] - s[YD])

    weight = (m_t + m_p + p[M_G]) * g
    g_limit = p[ADH_G] * p[DRV_FRAC_G] * weight
    g_traction = min(max(gantry_torque / p[R_G], -g_limit), g_limit)
    g_rolling = -p[CRR_G] * weight * math.tanh(s[YD] / p[V_EPS])

    f_buf_t, stroke_t = buffer_force(
        s[X], s[XD], p[X_LO], p[X_HI], p[KB_T], p[CB_T], p[STROKE_T], p[KS_T], p[CS_T]
    )
    f_buf_g, stroke_g = buffer_force(
        s[Y], s[YD], p[Y_LO], p[Y_HI], p[KB_G], p[CB_G], p[STROKE_G], p[KS_G], p[CS_G]
    )
    fx = traction + rolling + f_tx + f_buf_t
    fy = g_traction + g_rolling + f_gy + f_ty + f_buf_g

    # brakes (the trolley's hold follows its braked wheels' loads), rail clamps, storm pin
    ex, ey, ez = rope_direction_trig(th, ph, s_th, c_th, s_ph, c_ph, variant)
    hold_t = p[MU_HOLD_T] * sum_braked if braked_t else 0.0
    slide_t = p[MU_SLIDE_T] * sum_braked if braked_t else 0.0
    hold_g = p[HOLD_G] + max(s[PIN], 0.0) * p[PIN_F]
    f_brake_t = 0.0
    f_brake_g = 0.0
    pin_rate = 0.0
    if hold_t > 0.0 or hold_g > 0.0:
        x0_dd, y0_dd, _, _, _ = swing_accelerations_trig(
            th, s[THD], ph, s[PHD], l, l_d, l_dd, m_p, g,
            f_px, f_py, 0.0, m_t, m_t + p[M_G], fx, fy, True, True, variant,
            s_th, c_th, s_ph, c_ph,
        )  # fmt: skip
        a11, a12, a22 = carriage_inertia_dir(ex, ey, m_p, m_t, m_t + p[M_G], variant)
        f_brake_t, f_brake_g, _, slip_g = brake_forces(
            x0_dd, y0_dd, s[XD], s[YD], a11, a12, a22, hold_t, slide_t, hold_g, p[SLIDE_G]
        )
        if slip_g and s[PIN] > 0.0:
            pin_rate = -1.0 / PIN_SHEAR_TIME  # the load has reached the pin's design force

    x_dd, y_dd, th_dd, ph_dd, tension = swing_accelerations_trig(
        th, s[THD], ph, s[PHD], l, l_d, l_dd, m_p, g,
        f_px, f_py, 0.0, m_t, m_t + p[M_G], fx + f_brake_t, fy + f_brake_g, True, True, variant,
        s_th, c_th, s_ph, c_ph,
    )  # fmt: skip

    # rail forces on the trolley body. They act at rail level while the inertia sits at the
    # centre of mass, HC higher: the body pitches and rolls about the rail contacts. Along
    # the rails the force follows from the trolley's Newton law (drive or brake); across
    # them from friction (Dahl, with structural damping on the elastic deflection only, as
    # in the LuGre model) and the flanges.
    # the rail force without the pitch inertia (the buffer pushes at its own height)
    f_rx0 = m_t * x_dd - f_tx - f_buf_t - tension * ex
    slip_limit = p[MU_LAT] * sum_n
    d_flat = dahl_rate(s[FLAT], s[SD], p[K_LAT], slip_limit)
    friction = min(max(s[FLAT], -slip_limit), slip_limit) + p[C_LAT] * d_flat / p[K_LAT]
    f_ry = -friction + flange_force(s[S], s[SD], p[CLR], p[K_F], p[C_F])

    q_p = (
        p[XS_REL] * tension * ez
        - p[HS_REL] * tension * ex
        - p[HCP_REL] * f_tx
        - p[HB_REL] * f_buf_t
    )
    q_r = p[HC] * f_ry + p[YS_REL] * tension * ez - p[HS_REL] * tension * ey - p[HCP_REL] * f_ty
    for i in range(4):
        q_p += p[WX0 + i] * loads[i]
        q_r += p[WY0 + i] * loads[i]
    # pitch: I p'' = q_p + HC f_rx with f_rx = f_rx0 - m_t HC p'' (the CoM's x lags by HC p)
    pitch_dd = (q_p + p[HC] * f_rx0) / (p[I_PITCH] + m_t * p[HC] * p[HC])
    roll_dd = q_r / p[I_ROLL]
    f_z = sum_n - m_t * g + tension * ez

    ds[X] = s[XD]
    ds[XD] = x_dd
    ds[Y] = s[YD]
    ds[YD] = y_dd
    ds[TH] = s[THD]
    ds[THD] = th_dd
    ds[PH] = s[PHD]
    ds[PHD] = ph_dd
    ds[L] = l_d
    ds[W] = s[WD]
    ds[WD] = f_z / m_t
    ds[PITCH] = s[PITCHD]
    ds[PITCHD] = pitch_dd
    ds[ROLL] = s[ROLLD]
    ds[ROLLD] = roll_dd
    ds[S] = s[SD]
    # s is the rail-level point: the CoM moves by s - HC roll
    ds[SD] = (f_ry + f_ty + tension * ey) / m_t - y_dd + p[HC] * roll_dd
    ds[FLAT] = d_flat
    ds[PIN] = pin_rate

    portal = p[PORTAL] > 0.0
    v_sum = mx_t = my_t = 0.0
    if portal:
        # the trolley's wheels on the girder, about the portal's centre
        for i in range(4):
            v_sum += loads[i]
            mx_t += (s[X] + p[WX0 + i]) * loads[i]
            my_t += p[WY0 + i] * loads[i]
        f_gx = _drag(p[HALF_RHO] * p[CA_GX], wind_ref * p[WF_GX] * p[WCOS])
        # the trolley moves along the girder (x), the whole lump with the base along y
        girder_x = _girder_force(p[SHARE_GX], f_gx, f_tx, tension * ex, m_t * x_dd)
        girder_y = _girder_force(p[SHARE_GY], f_gy, f_ty, tension * ey, p[M_SW] * y_dd)
        acc = portal_accelerations(
            s[GW], s[GWD], s[GTX], s[GTXD], s[GTY], s[GTYD],
            s[GUX], s[GUXD], s[GUY], s[GUYD],
            p[HALF_SPAN], p[HALF_BASE], p[K_C], p[C_C], p[M_G], p[I_GX], p[I_GY], p[H_RAIL],
            p[K_SX], p[C_SX], p[K_SY], p[C_SY], p[M_SW], g, v_sum, mx_t, my_t,
            girder_x, girder_y, p[HB_G] * f_buf_g,
        )  # fmt: skip
        # five (coordinate, rate) pairs: heave, the two tilts, the two sways
        for j in range(5):
            ds[GW + 2 * j] = s[GW + 2 * j + 1]
            ds[GW + 2 * j + 1] = acc[j]
    else:
        for j in range(GW, GUYD + 1):
            ds[j] = 0.0

    if with_channels:
        # seated reference: the body on all four wheels under the current vertical loads
        q0 = -m_t * g + tension * ez
        q1 = p[XS_REL] * tension * ez
        q2 = p[YS_REL] * tension * ez
        for i in range(4):
            q0 -= p[K_W] * p[SETTLE0 + i]
            q1 -= p[K_W] * p[WX0 + i] * p[SETTLE0 + i]
            q2 -= p[K_W] * p[WY0 + i] * p[SETTLE0 + i]
        w_seat = p[KINV0] * q0 + p[KINV0 + 1] * q1 + p[KINV0 + 2] * q2
        ch[0] = t
        ch[1] = s[X]
        ch[2] = s[XD]
        ch[3] = s[Y]
        ch[4] = s[YD]
        ch[5] = s[TH]
        ch[6] = s[PH]
        ch[7] = s[THD]
        ch[8] = s[PHD]
        ch[9] = l
        ch[10] = tension
        for i in range(4):
            ch[_CH_LOAD + i] = loads[i]
        ch[15] = s[S] - p[HC] * s[ROLL]
        ch[16] = s[W] - w_seat
        ch[17] = wind
        ch[18] = torque
        ch[19] = gantry_torque
        ch[20] = l_d
        ch[21] = tension * p[TORQUE_ARM]
        ch[26] = s[PITCH]
        ch[27] = s[ROLL]
        ch[28] = x_dd
        ch[29] = abs(f_buf_t)
        ch[30] = stroke_t
        ch[31] = abs(f_buf_g)
        ch[32] = stroke_g
        ch[33] = f_brake_t
        ch[34] = f_brake_g
        ch[35] = max(s[PIN], 0.0)
        if portal:
            for i in range(4):
                n, z = corner_load(
                    i, s[GW], s[GWD], s[GTX], s[GTXD], s[GTY], s[GTYD],
                    p[HALF_SPAN], p[HALF_BASE], p[K_C], p[C_C],
                )  # fmt: skip
                ch[_CH_CORNER + i] = n
                ch[_CH_LIFT + i] = max(z, 0.0)
            ch[_CH_PORTAL] = s[GTX]
            ch[_CH_PORTAL + 1] = s[GTY]
            ch[_CH_PORTAL + 2] = s[GUX]
            ch[_CH_PORTAL + 3] = s[GUY]
            corners = (ch[_CH_CORNER], ch[_CH_CORNER + 1], ch[_CH_CORNER + 2], ch[_CH_CORNER + 3])
            ch[_CH_PORTAL + 4] = stability_margin(
                corners, p[HALF_SPAN], p[HALF_BASE], p[M_G] * g, v_sum, mx_t, my_t
            )
        else:
            for j in range(_CH_CORNER, _CH_PORTAL + 5):
                ch[j] = np.nan
