"""Implicit average-acceleration Newmark-β (γ = 1/2, β = 1/4) for the 2-DOF Hertzian bearing, compiled.

The paper solves its Eq. 5 by a "modified Newmark-β method"; the usual reading (Harsha's earlier papers,
PAPER.md §3) is the implicit trapezoidal rule on accelerations with Newton–Raphson iterations on the
Hertz force. Per step, with x₁ the unknown displacement at t + dt (Newmark 1959; Géradin & Rixen,
*Mechanical Vibrations*, 3rd ed., §7.3):

    a₁ = 4/dt²·(x₁ − x₀ − dt·v₀) − a₀,      v₁ = 2/dt·(x₁ − x₀) − v₀
    R(x₁) = m·a₁ + c·v₁ + F_c(x₁, t₁) − F_ext(t₁) = 0
    J = (4m/dt² + 2c/dt)·I + K_t,   K_t = Σ_i n·K·δ_i^{n−1} [cos², cs; cs, sin²]   (analytic Hertz tangent)

solved by Newton with the 2×2 system inverted in closed form, from a third-order predictor, stopping when
the next correction is provably below the tolerance (see `integrate`). The scheme is unconditionally
stable and second order; for a linear undamped system it conserves energy exactly (tested).

Hot-loop choices (measured, see docs/rig.md): at constant speed the cos/sin of the cage and shaft angles
advance by a rotation recurrence (no libm call per step; renormalised every step, carried in the state so
blocks continue bit for bit; on a speed ramp they are evaluated directly); the ball angles are the cage's
rotated by precomputed offsets; shaft, cage and spin angles are accumulated separately and wrapped to
[0, 2π) so precision does not decay on long runs; a race spall narrower than the ball spacing can lie
under one ball only, the nearest, so its profile is evaluated once per step, not once per ball; defect
deflections are computed once per step, not per Newton iteration; no allocation in the loop.

The housing mode of the sensor path (simulator.params.SensorPath) is integrated in the same loop by the
same (linear, so exact-solve) Newmark scheme, driven one-way by the ball contact forces.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi

# Parameter vector layout (float64), filled by simulator.model.pack_parameters.
P_M, P_C, P_W, P_ME, P_GAMMA, P_K, P_EXPO, P_NB, P_CAGE, P_SPIN, P_MH, P_CH, P_KH, P_TOL = range(14)
N_PARAMS = 14

# State vector layout: rotor (x, y, vx, vy, ax, ay), housing mode (hx, hy, hvx, hvy, hax, hay),
# angles (shaft, cage, ball spin) in [0, 2π), and the cumulative Newton iteration count.
S_X, S_Y, S_VX, S_VY, S_AX, S_AY = range(6)
S_HX, S_HY, S_HVX, S_HVY, S_HAX, S_HAY = range(6, 12)
S_SHAFT, S_CAGE, S_SPIN, S_ITER, S_STEPS = range(12, 17)
# cos/sin of the cage and shaft angles, advanced by rotation recurrences at constant speed.
S_CC, S_SC, S_CSH, S_SSH = range(17, 21)
# Rotor acceleration one step earlier (for the third-order Newton predictor).
S_AXP, S_AYP = range(21, 23)
N_STATE = 23

# Output columns, one row per output sample.
O_X, O_Y, O_VX, O_VY, O_AX, O_AY, O_HAX, O_HAY, O_SHAFT, O_CAGE = range(10)
N_OUT = 10

MAX_NEWTON = 50


def new_state(*, shaft: float = 0.0, cage: float = 0.0, spin: float = 0.0) -> np.ndarray:
    """A state vector at rest at the origin with the given angles (rad) and their cos/sin."""
    z = np.zeros(N_STATE)
    z[S_SHAFT], z[S_CAGE], z[S_SPIN] = shaft % TWO_PI, cage % TWO_PI, spin % TWO_PI
    z[S_CC], z[S_SC] = math.cos(z[S_CAGE]), math.sin(z[S_CAGE])
    z[S_CSH], z[S_SSH] = math.cos(z[S_SHAFT]), math.sin(z[S_SHAFT])
    return z


@njit(cache=True, inline="always", error_model="numpy")
def _profile(offset, hw, depth, edge, shape, radius, half_len):
    """Scalar twin of simulator.defects.profile: deflection (m) at angular offset (rad) from the centre."""
    w = offset - TWO_PI * math.floor((offset + math.pi) / TWO_PI)
    u = abs(w) / hw
    if u >= 1.0:
        return 0.0
    if shape == 0.0:
        g = (1.0 - u) / edge
        if g >= 1.0:
            return depth
        return depth * g * g * g * (g * (6.0 * g - 15.0) + 10.0)
    dist = (1.0 - u) * half_len
    drop = dist * dist / (2.0 * radius)
    return -min(depth, drop)


@njit(cache=True, error_model="numpy")
def integrate(z, p, defects, n_out, k_sub, dt, omega0, alpha, out):
    """Advance the state ``z`` (N_STATE,) in place by n_out·k_sub steps of ``dt`` s, writing ``out``.

    Parameters
    ----------
    z : (N_STATE,) float64, state at the start; on return the state at the end (carried across blocks).
    p : (N_PARAMS,) float64, see P_* (SI).   defects : (n, 9) float64 table of simulator.defects.
    n_out, k_sub : output samples, and integration steps per output sample.
    dt : step, s.   omega0, alpha : shaft speed at the block start (rad/s) and its constant rate (rad/s²).
    out : (n_out, N_OUT) float64, filled with the state at the end of every k_sub-th step.
    """
    m, c, w_load, me = p[P_M], p[P_C], p[P_W], p[P_ME]
    gam, kh_ertz, expo = p[P_GAMMA], p[P_K], p[P_EXPO]
    nb = int(p[P_NB])
    cage_ratio, spin_ratio = p[P_CAGE], p[P_SPIN]
    mh, ch, kh = p[P_MH], p[P_CH], p[P_KH]
    tol = p[P_TOL]
    sqrt_law = expo == 1.5
    nd = defects.shape[0]

    cb = np.empty(nb)
    sb = np.empty(nb)
    offs = np.empty(nb)
    for i in range(nb):
        offs[i] = TWO_PI * i / nb
        cb[i] = math.cos(offs[i])
        sb[i] = math.sin(offs[i])
    ci = np.empty(nb)
    si = np.empty(nb)
    sd = np.empty(nb)

    c4 = 4.0 / (dt * dt)
    c2 = 2.0 / dt
    j0 = m * c4 + c * c2
    use_housing = mh > 0.0
    hj = mh * c4 + ch * c2 + kh

    beta = TWO_PI / nb
    ramp = alpha != 0.0
    # Rotation increments at constant speed (unused on a ramp).
    dcage = omega0 * dt * cage_ratio
    rc_c, rc_s = math.cos(dcage), math.sin(dcage)
    rs_c, rs_s = math.cos(omega0 * dt), math.sin(omega0 * dt)
    cc, sc, csh, ssh = z[S_CC], z[S_SC], z[S_CSH], z[S_SSH]

    x, y, vx, vy, ax, ay = z[S_X], z[S_Y], z[S_VX], z[S_VY], z[S_AX], z[S_AY]
    axp, ayp = z[S_AXP], z[S_AYP]
    # Newton stops when the next correction is provably below tol: Kt ⪰ 0 makes |J⁻¹| ≤ 1/j0, and the
    # Hertz remainder |f(δ+e) − f(δ) − f'(δ)e| ≤ 1.5·K·|e|^{3/2} for every δ (contact onset included),
    # so after an update e the residual left is ≤ Nb·1.5·K·e^{3/2} and the next update ≤ that / j0.
    remainder = 1.5 * nb * kh_ertz / j0
    hx, hy, hvx, hvy, hax, hay = z[S_HX], z[S_HY], z[S_HVX], z[S_HVY], z[S_HAX], z[S_HAY]
    shaft, cage, spin = z[S_SHAFT], z[S_CAGE], z[S_SPIN]
    iters = 0
    step = 0
    for j in range(n_out):
        for _k in range(k_sub):
            # Shaft angle over the step, exact for a linear speed ramp.
            w_n = omega0 + alpha * (step * dt)
            dphi = w_n * dt + 0.5 * alpha * dt * dt
            w1 = w_n + alpha * dt
            step += 1
            shaft += dphi
            while shaft >= TWO_PI:
                shaft -= TWO_PI
            cage += dphi * cage_ratio
            while cage >= TWO_PI:
                cage -= TWO_PI
            spin += dphi * spin_ratio
            while spin >= TWO_PI:
                spin -= TWO_PI
            if ramp:
                cc = math.cos(cage)
                sc = math.sin(cage)
                csh = math.cos(shaft)
                ssh = math.sin(shaft)
            else:
                t1 = cc * rc_c - sc * rc_s
                sc = sc * rc_c + cc * rc_s
                g1 = 1.5 - 0.5 * (t1 * t1 + sc * sc)  # first-order renormalisation onto the unit circle
                cc = t1 * g1
                sc *= g1
                t1 = csh * rs_c - ssh * rs_s
                ssh = ssh * rs_c + csh * rs_s
                g1 = 1.5 - 0.5 * (t1 * t1 + ssh * ssh)
                csh = t1 * g1
                ssh *= g1
            for i in range(nb):
                ci[i] = cc * cb[i] - sc * sb[i]
                si[i] = sc * cb[i] + cc * sb[i]
                sd[i] = -gam
            for q in range(nd):
                kind = defects[q, 0]
                pos = defects[q, 1]
                hw, depth, edge = defects[q, 2], defects[q, 3], defects[q, 4]
                shape, radius, half_len = defects[q, 5], defects[q, 7], defects[q, 8]
                if kind == 2.0:
                    b = int(defects[q, 6])
                    sd[b] += _profile(spin - pos, hw, depth, edge, shape, radius, half_len)
                    sd[b] += _profile(spin - pos - math.pi, hw, depth, edge, shape, radius, half_len)
                else:
                    ref = pos if kind == 0.0 else pos + shaft
                    if hw < 0.5 * beta:
                        # Only the ball nearest the spall centre can be over it.
                        jn = math.floor((ref - cage) / beta + 0.5)
                        b = int(jn) % nb
                        sd[b] += _profile(cage + jn * beta - ref, hw, depth, edge, shape, radius, half_len)
                    else:
                        for i in range(nb):
                            sd[i] += _profile(cage + offs[i] - ref, hw, depth, edge, shape, radius, half_len)
            fx = w_load + me * (w1 * w1 * csh + alpha * ssh)
            fy = me * (w1 * w1 * ssh - alpha * csh)

            # Newton on x1: R = j0·x1 − (m·bx + c·ux + F) + Fc(x1).
            bx = c4 * (x + dt * vx) + ax
            by = c4 * (y + dt * vy) + ay
            ux = c2 * x + vx
            uy = c2 * y + vy
            rhs_x = m * bx + c * ux + fx
            rhs_y = m * by + c * uy + fy
            # Predictor: Taylor to third order, the jerk from the last two accelerations.
            x1 = x + dt * vx + dt * dt * (0.5 * ax + (ax - axp) / 6.0)
            y1 = y + dt * vy + dt * dt * (0.5 * ay + (ay - ayp) / 6.0)
            fcx = 0.0
            fcy = 0.0
            for _it in range(MAX_NEWTON):
                fcx = 0.0
                fcy = 0.0
                kxx = 0.0
                kxy = 0.0
                kyy = 0.0
                for i in range(nb):
                    d = x1 * ci[i] + y1 * si[i] + sd[i]
                    if d > 0.0:
                        if sqrt_law:
                            sq = math.sqrt(d)
                            f = kh_ertz * d * sq
                            kt = 1.5 * kh_ertz * sq
                        else:
                            f = kh_ertz * d ** expo
                            kt = expo * kh_ertz * d ** (expo - 1.0)
                        fcx += f * ci[i]
                        fcy += f * si[i]
                        kxx += kt * ci[i] * ci[i]
                        kxy += kt * ci[i] * si[i]
                        kyy += kt * si[i] * si[i]
                rx = j0 * x1 + fcx - rhs_x
                ry = j0 * y1 + fcy - rhs_y
                a11 = j0 + kxx
                a22 = j0 + kyy
                det = a11 * a22 - kxy * kxy
                dx = -(a22 * rx - kxy * ry) / det
                dy = -(a11 * ry - kxy * rx) / det
                x1 += dx
                y1 += dy
                iters += 1
                e = abs(dx) + abs(dy)
                if e <= tol or (sqrt_law and remainder * e * math.sqrt(e) <= tol):
                    break
            # Contact force at the accepted x1 (for the housing), to first order in the last update.
            fcx += kxx * dx + kxy * dy
            fcy += kxy * dx + kyy * dy
            axp = ax
            ayp = ay
            ax = c4 * x1 - bx
            ay = c4 * y1 - by
            vx = c2 * x1 - ux
            vy = c2 * y1 - uy
            x = x1
            y = y1

            if use_housing:
                # The balls push the outer race (and the housing) with +Fc; linear Newmark, exact solve.
                hbx = c4 * (hx + dt * hvx) + hax
                hby = c4 * (hy + dt * hvy) + hay
                hux = c2 * hx + hvx
                huy = c2 * hy + hvy
                hx1 = (fcx + mh * hbx + ch * hux) / hj
                hy1 = (fcy + mh * hby + ch * huy) / hj
                hax = c4 * hx1 - hbx
                hay = c4 * hy1 - hby
                hvx = c2 * hx1 - hux
                hvy = c2 * hy1 - huy
                hx = hx1
                hy = hy1
        out[j, O_X] = x
        out[j, O_Y] = y
        out[j, O_VX] = vx
        out[j, O_VY] = vy
        out[j, O_AX] = ax
        out[j, O_AY] = ay
        out[j, O_HAX] = hax
        out[j, O_HAY] = hay
        out[j, O_SHAFT] = shaft
        out[j, O_CAGE] = cage

    z[S_X], z[S_Y], z[S_VX], z[S_VY], z[S_AX], z[S_AY] = x, y, vx, vy, ax, ay
    z[S_AXP], z[S_AYP] = axp, ayp
    z[S_HX], z[S_HY], z[S_HVX], z[S_HVY], z[S_HAX], z[S_HAY] = hx, hy, hvx, hvy, hax, hay
    z[S_SHAFT], z[S_CAGE], z[S_SPIN] = shaft, cage, spin
    z[S_CC], z[S_SC], z[S_CSH], z[S_SSH] = cc, sc, csh, ssh
    z[S_ITER] += iters
    z[S_STEPS] += step
