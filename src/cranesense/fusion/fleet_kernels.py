"""Numba kernels of the vectorised fusion bank: every crane's filters in one call per step.

The arithmetic is that of the one-crane reference, :class:`~cranesense.fusion.loop.Fusion`
(:mod:`~cranesense.fusion.preprocess`, :mod:`~cranesense.fusion.kalman`,
:mod:`~cranesense.fusion.verify`), written out over arrays: a row ``b`` of a batch is crane slot
``slots[b]``; per-slot state arrays are indexed ``[slot, channel]``. Readings arrive padded with
NaN to the batch's most readings per channel (a NaN reading is skipped, as the reference skips
non-finite readings). SI units, as the channels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK, DEAD, STUCK, SPIKING = 0, 1, 2, 3
STATE_NAMES = ("ok", "dead", "stuck", "spiking")
RANDOM_WALK, RANDOM_WALK_ANGLE, CONSTANT_VELOCITY = 0, 1, 2


@njit(cache=True)
def _init(kind, s, c, z, r, x, v, p00, p01, p11):
    # ScalarKalman.reset / ConstantVelocity.reset
    x[s, c] = z
    p00[s, c] = r
    if kind == CONSTANT_VELOCITY:
        v[s, c] = 0.0
        p01[s, c] = 0.0
        p11[s, c] = 0.01


@njit(cache=True)
def pre_step(
    slots,
    times,
    new_move,
    readings,
    kind,
    q,
    r,
    dt,
    cq,
    noisy,
    dead_after,
    keep,
    gate,
    stuck_after,
    spike_count,
    restart_after,
    x,
    v,
    p00,
    p01,
    p11,
    started,
    last_time,
    recent,
    recent_n,
    recent_pos,
    rej,
    rej_n,
    rej_pos,
    rej_sum,
    in_a_row,
    state,
    acc_sum,
    acc_n,
):
    """Every channel of the cranes ``slots``: predict to the step, fold in its readings.

    ``acc_sum``/``acc_n`` (per row and channel) receive the sum and count of the readings the
    filter accepted in this step. ``cq`` holds the constant-velocity process noise per channel
    (``q00, q01, q11``).
    """
    n_rows = slots.size
    n_ch = kind.size
    n_read = readings.shape[2]
    g2 = gate * gate
    win = rej.shape[2]
    for b in range(n_rows):
        s = slots[b]
        t = times[b]
        for c in range(n_ch):
            kd = kind[c]
            rc = r[c]
            if new_move[b] and not keep[c]:
                started[s, c] = False
                in_a_row[s, c] = 0
            if last_time[s, c] == -np.inf:
                last_time[s, c] = t  # the dead-sensor clock starts with the stream
            acc_sum[b, c] = 0.0
            acc_n[b, c] = 0
            if kd == CONSTANT_VELOCITY:
                d = dt
                x[s, c] += v[s, c] * d
                p00[s, c] += 2.0 * d * p01[s, c] + d * d * p11[s, c] + cq[c, 0]
                p01[s, c] += d * p11[s, c] + cq[c, 1]
                p11[s, c] += cq[c, 2]
            else:
                p00[s, c] += q[c]
            for k in range(n_read):
                z = readings[b, c, k]
                if not math.isfinite(z):
                    continue
                last_time[s, c] = t
                recent[s, c, recent_pos[s, c]] = z
                recent_pos[s, c] = (recent_pos[s, c] + 1) % stuck_after
                if recent_n[s, c] < stuck_after:
                    recent_n[s, c] += 1
                if noisy[c] and recent_n[s, c] == stuck_after:
                    lo = recent[s, c, 0]
                    hi = lo
                    for j in range(1, stuck_after):
                        w = recent[s, c, j]
                        lo = min(lo, w)
                        hi = max(hi, w)
                    if hi == lo:
                        state[s, c] = STUCK
                        continue
                if state[s, c] == STUCK:
                    state[s, c] = OK
                if not started[s, c]:
                    _init(kd, s, c, z, rc, x, v, p00, p01, p11)
                    started[s, c] = True
                    in_a_row[s, c] = 0
                    acc_sum[b, c] += z
                    acc_n[b, c] += 1
                    rejected = False
                else:
                    nu = z - x[s, c]
                    if kd == RANDOM_WALK_ANGLE:
                        nu = (nu + math.pi) % (2.0 * math.pi) - math.pi
                    sv = p00[s, c] + rc
                    ok = not (nu * nu > g2 * sv)
                    if ok:
                        if kd == CONSTANT_VELOCITY:
                            k0 = p00[s, c] / sv
                            k1 = p01[s, c] / sv
                            x[s, c] += k0 * nu
                            v[s, c] += k1 * nu
                            a00, a01, a11 = p00[s, c], p01[s, c], p11[s, c]
                            p00[s, c] = (1.0 - k0) ** 2 * a00 + k0 * k0 * rc
                            p01[s, c] = (1.0 - k0) * (a01 - k1 * a00) + k0 * k1 * rc
                            p11[s, c] = k1 * k1 * a00 - 2.0 * k1 * a01 + a11 + k1 * k1 * rc
                        else:
                            kg = p00[s, c] / sv
                            x[s, c] += kg * nu
                            p00[s, c] = (1.0 - kg) ** 2 * p00[s, c] + kg * kg * rc
                        in_a_row[s, c] = 0
                        acc_sum[b, c] += z
                        acc_n[b, c] += 1
                    else:
                        in_a_row[s, c] += 1
                        if in_a_row[s, c] >= restart_after:
                            _init(kd, s, c, z, rc, x, v, p00, p01, p11)
                            started[s, c] = True
                            in_a_row[s, c] = 0
                    rejected = not ok
                # the spike window: a ring of the last ``win`` accept/reject outcomes
                pos = rej_pos[s, c]
                if rej_n[s, c] == win:
                    rej_sum[s, c] -= rej[s, c, pos]
                else:
                    rej_n[s, c] += 1
                rej[s, c, pos] = 1 if rejected else 0
                rej_sum[s, c] += rej[s, c, pos]
                rej_pos[s, c] = (pos + 1) % win
            if t - last_time[s, c] > dead_after[c]:
                state[s, c] = DEAD
            elif state[s, c] == DEAD:
                state[s, c] = OK
            if state[s, c] == OK or state[s, c] == SPIKING:
                state[s, c] = SPIKING if rej_sum[s, c] >= spike_count else OK


@njit(cache=True)
def _project(loads, demand, out):
    # verify.project_on_balance, in place into ``out``
    n = loads.size
    for i in range(n):
        out[i] = max(loads[i], 0.0)
    for _ in range(n):
        n_on = 0
        total = 0.0
        for i in range(n):
            total += out[i]
            if out[i] > 0.0:
                n_on += 1
        if n_on == 0:
            for i in range(n):
                out[i] = demand / n
            return
        share = (demand - total) / n_on
        neg = False
        for i in range(n):
            out[i] = out[i] + share if out[i] > 0.0 else 0.0
            if out[i] < 0.0:
                neg = True
        if not neg:
            return
        for i in range(n):
            out[i] = max(out[i], 0.0)


@njit(cache=True)
def complete_step(
    slots,
    times,
    y,
    waiting,
    nominal,
    flagged,
    gap_ch,
    tension_ch,
    theta_ch,
    phi_ch,
    lat_ch,
    fx,
    started,
    state,
    acc_sum,
    acc_n,
    consts,
    q_load,
    q_lat,
    plane,
    weights,
    stiffness,
    bias_x,
    bias_p,
    drift,
    cycle_sum,
    cycle_n,
    cycle_end,
    window,
    win_n,
    win_head,
    young,
    rule_count,
    error,
    loads,
    lateral,
    physics,
    measured,
    demand_out,
    fired,
):
    """Correct, verify and fold one step for the cranes ``slots`` (after the model step).

    ``consts`` is ``(trolley weight [N], model rate [Hz], stiffness tau [s], load-bias variance,
    lateral-bias variance, flange clearance [m], cycle [s], epsilon, consecutive cycles)``;
    ``q_load``/``q_lat`` the bias process variances ``(normal, while drift is detected)``.
    ``fired[b]`` is set where the drift rule fires for the first time (``drift`` is then set).
    """
    mt_g, rate, k_tau, r_load, r_lat, clear, cycle, eps, n_consec = (
        consts[0],
        consts[1],
        consts[2],
        consts[3],
        consts[4],
        consts[5],
        consts[6],
        consts[7],
        consts[8],
    )
    n_win = weights.size
    g_f = np.empty(4)
    raw = np.empty(4)
    n_raw = np.empty(4)
    tmp = np.empty(4)
    proj = np.empty(4)
    res = np.empty(6)
    for b in range(slots.size):
        s = slots[b]
        t = times[b]
        wait = waiting[b]
        fired[b] = False
        gaps_ok = True
        for i in range(4):
            c = gap_ch[i]
            ok = started[s, c] and state[s, c] != DEAD and state[s, c] != STUCK
            g_f[i] = fx[s, c]
            raw[i] = acc_sum[b, c] / acc_n[b, c] if ok and acc_n[b, c] > 0 else np.nan
            gaps_ok = gaps_ok and ok
        tc = tension_ch
        tension_ok = started[s, tc] and state[s, tc] != DEAD and state[s, tc] != STUCK
        if tension_ok:
            demand = mt_g + fx[s, tc] * math.cos(fx[s, theta_ch]) * math.cos(fx[s, phi_ch])
        else:
            demand = np.nan
        k = stiffness[s]
        all_on = True
        for i in range(4):
            physics[b, i] = max(0.0, -k * g_f[i])
            if not physics[b, i] > 0.1 * nominal[b, i]:
                all_on = False
        if gaps_ok and tension_ok and all_on:
            a = min(1.0 / (rate * k_tau), 1.0)
            gsum = g_f[0] + g_f[1] + g_f[2] + g_f[3]
            k += a * (demand / max(-gsum, 1e-9) - k)
            stiffness[s] = k
        for i in range(4):
            n_raw[i] = max(0.0, -k * raw[i]) if math.isfinite(raw[i]) else np.nan
        j = 1 if drift[s] else 0
        for i in range(4):
            bias_p[s, i] += q_load[j]
            if math.isfinite(n_raw[i]):
                nu = n_raw[i] - y[b, i] - bias_x[s, i]
                sv = bias_p[s, i] + r_load
                if not (nu * nu > 36.0 * sv):
                    kg = bias_p[s, i] / sv
                    bias_x[s, i] += kg * nu
                    bias_p[s, i] = (1.0 - kg) ** 2 * bias_p[s, i] + kg * kg * r_load
        lc = lat_ch
        lat_ok = started[s, lc] and state[s, lc] != DEAD and state[s, lc] != STUCK
        lat_raw = acc_sum[b, lc] / acc_n[b, lc] if lat_ok and acc_n[b, lc] > 0 else np.nan
        bias_p[s, 4] += q_lat[j]
        if math.isfinite(lat_raw):
            nu = lat_raw - y[b, 4] - bias_x[s, 4]
            sv = bias_p[s, 4] + r_lat
            if not (nu * nu > 36.0 * sv):
                kg = bias_p[s, 4] / sv
                bias_x[s, 4] += kg * nu
                bias_p[s, 4] = (1.0 - kg) ** 2 * bias_p[s, 4] + kg * kg * r_lat
        for i in range(4):
            # the gap sensors carry the first instants of a move
            tmp[i] = physics[b, i] if wait else y[b, i] + bias_x[s, i]
        if math.isfinite(demand):
            _project(tmp, demand, proj)
            for i in range(4):
                loads[b, i] = proj[i]
        else:
            for i in range(4):
                loads[b, i] = max(tmp[i], 0.0)
        lateral[b] = y[b, 4] + bias_x[s, 4]

        # verification residuals, signed, relative
        for i in range(4):
            res[i] = (n_raw[i] - y[b, i]) / nominal[b, i]
        res[4] = (lat_raw - y[b, 4]) / clear
        nom_sum = nominal[b, 0] + nominal[b, 1] + nominal[b, 2] + nominal[b, 3]
        if math.isfinite(demand):
            res[5] = ((y[b, 0] + y[b, 1] + y[b, 2] + y[b, 3]) - demand) / nom_sum
        else:
            res[5] = np.nan
        if not wait:
            for i in range(6):
                if math.isfinite(res[i]):
                    cycle_sum[s, i] += res[i]
                    cycle_n[s, i] += 1.0
        if t >= cycle_end[s]:
            if math.isfinite(cycle_end[s]):
                head = (win_head[s] + 1) % n_win
                win_head[s] = head
                if win_n[s] < n_win:
                    win_n[s] += 1
                for i in range(6):
                    n_i = cycle_n[s, i]
                    window[s, head, i] = cycle_sum[s, i] / max(n_i, 1.0) if n_i > 0 else np.nan
                worst = 0.0
                for i in range(6):
                    num = 0.0
                    tot = 0.0
                    for age in range(win_n[s]):
                        v = window[s, (head - age) % n_win, i]
                        if math.isfinite(v):
                            num += v * weights[age]
                            tot += weights[age]
                    # only the weight the window has seen so far counts
                    mean = num / max(tot, 1e-300) if tot > 0 else 0.0
                    worst = max(worst, abs(mean))
                error[s] = worst
                young[s] = max(young[s] - 1, 0)
                e = worst if young[s] == 0 else 0.0
                rule_count[s] = rule_count[s] + 1 if e > eps else 0
                if rule_count[s] >= n_consec and not drift[s]:
                    drift[s] = True
                    fired[b] = True
            for i in range(6):
                cycle_sum[s, i] = 0.0
                cycle_n[s, i] = 0.0
            cycle_end[s] = t + cycle - 1e-9

        total = demand if math.isfinite(demand) else nom_sum
        lift = g_f[0] * plane[0] + g_f[1] * plane[1] + g_f[2] * plane[2] + g_f[3] * plane[3]
        lift += total / (4.0 * k)
        for i in range(4):
            measured[b, i] = np.nan if flagged[b] else n_raw[i]
        measured[b, 4] = np.nan if flagged[b] else fx[s, lc]
        measured[b, 5] = np.nan if flagged[b] else lift
        demand_out[b] = total
