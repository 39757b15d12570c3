"""numba kernel of the flood model: local-inertial shallow water (private).

Staggered grid: depth ``h`` at cell centres (ny, nx); unit-width discharges
``qx`` on the faces between columns (ny, nx + 1) and ``qy`` on the faces
between rows (ny + 1, nx), m^2/s. The momentum update is the semi-implicit
local-inertial scheme of Bates et al. (2010) with the theta-weighting of de
Almeida et al. (2012):

    q' = [theta q + (1 - theta)/2 (q_prev + q_next) - g h_f dt dEta/dx]
         / [1 + g dt n^2 |q| / h_f^(7/3)]

with ``h_f = max(eta_L, eta_R) - max(z_L, z_R)`` the flow depth at the face.
The friction term is implicit, so the only stability limit is the gravity-wave
CFL ``dt <= alpha dx / sqrt(g h_max)`` (proportional to dx, not dx^2 as for an
explicit diffusive-wave step), and ponded flat ground is harmless.

Positivity: before the continuity update, the outgoing fluxes of every cell
are scaled so that they cannot take out more water than the cell holds plus
what falls on it in the step; the scaled flux is the one both neighbours see,
so mass is conserved exactly (to round-off).

Froude limit (optional, ``froude_max`` > 0): the local-inertial scheme is not
stable for supercritical flow (de Almeida and Bates 2013), which steep terrain
at 30 m makes: on the whole Big Tujunga catchment it let cell velocities reach
thousands of m/s. As LISFLOOD-FP's Froude limiter does, each face's new
discharge is clipped to ``froude_max h_f sqrt(g h_f)``.

Boundaries per side: 0 = closed (no flux), 1 = free outflow (normal-depth flux
``h^(5/3) sqrt(S) / n`` outwards, S = max(outward bed slope, S_min)), 2 = free
overfall (the flux of the Riemann problem between the edge cell and dry ground
below it, :func:`overfall_q`: the edge drains at up to critical flow, whatever
the slope).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

G = 9.81
#: Depth below which a face carries no flow and a cell has no velocity, m.
H_DRY = 1e-4


@njit(cache=True, nogil=True)
def rain_field(
    clouds: np.ndarray, t: float, xc: np.ndarray, yc: np.ndarray, out: np.ndarray
) -> None:
    """Rain rate (m/s) of Gaussian clouds at time ``t``, into ``out`` (ny, nx).

    ``clouds``: (m, 6) rows (x0 m, y0 m, spread m, rate m/s, vx m/s, vy m/s);
    the peak rate is ``rate`` at the centre, which moves with (vx, vy).
    """
    ny, nx = out.shape
    out[:, :] = 0.0
    ex = np.empty(nx)
    ey = np.empty(ny)
    for c in range(clouds.shape[0]):
        x0 = clouds[c, 0] + clouds[c, 4] * t
        y0 = clouds[c, 1] + clouds[c, 5] * t
        s2 = 2.0 * clouds[c, 2] * clouds[c, 2]
        r = clouds[c, 3]
        # the Gaussian is separable: nx + ny exponentials, not nx * ny
        for j in range(nx):
            ex[j] = np.exp(-((xc[j] - x0) ** 2) / s2)
        for i in range(ny):
            ey[i] = r * np.exp(-((yc[i] - y0) ** 2) / s2)
        for i in range(ny):
            for j in range(nx):
                out[i, j] += ey[i] * ex[j]


#: Bias of the exponent for a first cube-root guess from the bits of a double (x's
#: integer image divided by 3, the exponent bias put back; tuned so that the guess is
#: within 3.2 % of the root everywhere).
_CBRT_MAGIC = 0x2A9F7893782DA1CE


@intrinsic
def _bits(typingctx, x):
    """The IEEE 754 bits of a float64 as an int64 (a bitcast, no memory)."""

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _float(typingctx, x):
    """The float64 whose IEEE 754 bits are the int64 ``x``."""

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


#: What the two intrinsics are, called from jitted code (mypy sees their typing signature)
_to_bits = cast(Callable[[float], int], _bits)
_from_bits = cast(Callable[[int], float], _float)


@njit(cache=True, nogil=True, inline="always")
def fast_cbrt(x: float) -> float:
    """Cube root of ``1e-100 < x < 1e100`` (a depth in m) to round-off (relative error
    below 1e-14; the cubes overflow beyond that range), about 3.5x faster
    than ``np.cbrt``, which took three quarters of the model's time (for h^(7/3) in the
    friction term of every wet face).

    A guess from the bits of ``x``, then two Halley steps, each cubing the relative error.
    """
    y = _from_bits(_to_bits(x) // 3 + _CBRT_MAGIC)
    y3 = y * y * y
    y = y * (y3 + 2.0 * x) / (2.0 * y3 + x)
    y3 = y * y * y
    return y * (y3 + 2.0 * x) / (2.0 * y3 + x)


@njit(cache=True, nogil=True)
def overfall_q(h: float, un: float) -> float:
    """Outward unit discharge (m^2/s) over a free overfall from a cell of depth ``h`` whose
    water moves outwards at ``un`` m/s: the exact Riemann solution at the edge against a
    dry bed (Ritter's dam break when ``un = 0``: q = 8/27 sqrt(g) h^1.5; critical flow
    sqrt(g h^3) once ``un`` reaches sqrt(g h); all of the cell's flow beyond).
    """
    if h <= H_DRY:
        return 0.0
    c = np.sqrt(G * h)
    if un >= c:
        return h * un
    w = un + 2.0 * c
    if w <= 0.0:
        return 0.0
    return w * w * w / (27.0 * G)


# house-rules: long function: numba kernel: the flood model's whole time loop (fluxes, friction, rain, outputs) in one function on purpose, for speed
@njit(cache=True, nogil=True)
def simulate(
    z: np.ndarray,
    manning: np.ndarray,
    h0: np.ndarray,
    clouds: np.ndarray,
    rain_factor: np.ndarray,
    infiltration: float,
    dx: float,
    dy: float,
    bc: np.ndarray,
    s_min: float,
    theta: float,
    alpha: float,
    dt_max: float,
    froude_max: float,
    out_times: np.ndarray,
    depth_out: np.ndarray,
    vx_out: np.ndarray,
    vy_out: np.ndarray,
    budget: np.ndarray,
) -> int:
    """Run the model; returns the number of time steps taken.

    ``rain_factor``: (ny, nx) multiplier of the clouds' rain per cell (ones for none),
    applied once each time the rain field is computed.
    ``froude_max``: when > 0, every face's discharge is limited to that Froude number,
    ``|q| <= froude_max h_f sqrt(g h_f)`` (0: no limit).
    ``bc``: (4,) int codes of the west, east, north (row 0), south sides.
    ``out_times``: (T,) increasing output times, s (the run ends at the last).
    ``depth_out``/``vx_out``/``vy_out``: (T, ny, nx) outputs at those times
    (velocities at cell centres, m/s; +x = increasing column, +y = increasing
    row). ``budget``: (5,) receives volumes in m^3: rain in, infiltrated,
    outflow, initial storage, final storage.
    """
    ny, nx = z.shape
    h = h0.copy()
    # h^(1/3) of every wet cell, for the friction term of the faces whose flow depth is
    # that cell's depth (where the higher water surface and the higher bed are on the same
    # side: most wet faces); the others take their own cube root
    h13 = np.zeros((ny, nx))
    for i in range(ny):
        for j in range(nx):
            if h[i, j] > H_DRY:
                h13[i, j] = fast_cbrt(h[i, j])
    qx = np.zeros((ny, nx + 1))
    qy = np.zeros((ny + 1, nx))
    qxn = np.zeros((ny, nx + 1))
    qyn = np.zeros((ny + 1, nx))
    rain = np.zeros((ny, nx))
    scale = np.ones((ny, nx))
    xc = (np.arange(nx) + 0.5) * dx
    yc = (np.arange(ny) + 0.5) * dy
    area = dx * dy
    idx = 1.0 / dx
    idy = 1.0 / dy
    rain_in = 0.0
    infil = 0.0
    outflow = 0.0
    storage0 = h.sum() * area
    t = 0.0
    steps = 0
    k_out = 0
    vmax = 0.0
    hmax = h.max()
    moving = False
    for c in range(clouds.shape[0]):
        if clouds[c, 4] != 0.0 or clouds[c, 5] != 0.0:
            moving = True
    while k_out < out_times.shape[0]:
        # time step: CFL on the gravity-wave speed plus the flow speed
        dt = dt_max
        if hmax > H_DRY:
            dt = min(dt, alpha * min(dx, dy) / (np.sqrt(G * hmax) + vmax))
        if t + dt >= out_times[k_out] - 1e-9:
            dt = out_times[k_out] - t
        if moving or steps == 0:
            rain_field(clouds, t + 0.5 * dt, xc, yc, rain)
            for i in range(ny):
                for j in range(nx):
                    rain[i, j] *= rain_factor[i, j]
        vmax_new = 0.0
        gdt = G * dt
        gdt_dx = gdt / dx
        gdt_dy = gdt / dy
        # momentum, interior x faces
        for i in range(ny):
            for j in range(1, nx):
                zl = z[i, j - 1]
                zr = z[i, j]
                el = h[i, j - 1] + zl
                er = h[i, j] + zr
                # hf = max(el, er) - max(zl, zr), and its cube root
                if el >= er:
                    hf = h[i, j - 1] if zl >= zr else el - zr
                    c13 = h13[i, j - 1] if zl >= zr else -1.0
                else:
                    hf = h[i, j] if zr >= zl else er - zl
                    c13 = h13[i, j] if zr >= zl else -1.0
                if hf <= H_DRY:
                    qxn[i, j] = 0.0
                    continue
                nf = 0.5 * (manning[i, j - 1] + manning[i, j])
                q = qx[i, j]
                if theta < 1.0 and 1 < j < nx - 1:
                    q = theta * q + 0.5 * (1.0 - theta) * (qx[i, j - 1] + qx[i, j + 1])
                num = q - gdt_dx * hf * (er - el)
                # num / (1 + g dt n^2 |q| / hf^(7/3)), with one division
                h73 = hf * hf * (c13 if c13 >= 0.0 else fast_cbrt(hf))
                qn = num * h73 / (h73 + gdt * nf * nf * abs(qx[i, j]))
                if froude_max > 0.0:
                    qcap = froude_max * hf * np.sqrt(G * hf)
                    qn = min(max(qn, -qcap), qcap)
                qxn[i, j] = qn
                if abs(qn) > vmax_new * hf:
                    vmax_new = abs(qn) / hf
        for i in range(1, ny):
            for j in range(nx):
                zu = z[i - 1, j]
                zd = z[i, j]
                eu = h[i - 1, j] + zu
                ed = h[i, j] + zd
                if eu >= ed:
                    hf = h[i - 1, j] if zu >= zd else eu - zd
                    c13 = h13[i - 1, j] if zu >= zd else -1.0
                else:
                    hf = h[i, j] if zd >= zu else ed - zu
                    c13 = h13[i, j] if zd >= zu else -1.0
                if hf <= H_DRY:
                    qyn[i, j] = 0.0
                    continue
                nf = 0.5 * (manning[i - 1, j] + manning[i, j])
                q = qy[i, j]
                if theta < 1.0 and 1 < i < ny - 1:
                    q = theta * q + 0.5 * (1.0 - theta) * (qy[i - 1, j] + qy[i + 1, j])
                num = q - gdt_dy * hf * (ed - eu)
                # num / (1 + g dt n^2 |q| / hf^(7/3)), with one division
                h73 = hf * hf * (c13 if c13 >= 0.0 else fast_cbrt(hf))
                qn = num * h73 / (h73 + gdt * nf * nf * abs(qy[i, j]))
                if froude_max > 0.0:
                    qcap = froude_max * hf * np.sqrt(G * hf)
                    qn = min(max(qn, -qcap), qcap)
                qyn[i, j] = qn
                if abs(qn) > vmax_new * hf:
                    vmax_new = abs(qn) / hf
        # boundary faces: closed, free outflow at normal depth, or free overfall
        for i in range(ny):
            qxn[i, 0] = 0.0
            qxn[i, nx] = 0.0
            if bc[0] == 1 and h[i, 0] > H_DRY:
                sl = (z[i, 1] - z[i, 0]) / dx if nx > 1 else 0.0
                qxn[i, 0] = -(h[i, 0] ** (5.0 / 3.0)) * np.sqrt(max(sl, s_min)) / manning[i, 0]
            elif bc[0] == 2:
                qxn[i, 0] = -overfall_q(h[i, 0], -0.5 * (qx[i, 0] + qx[i, 1]) / max(h[i, 0], H_DRY))
            if bc[1] == 1 and h[i, nx - 1] > H_DRY:
                sl = (z[i, nx - 2] - z[i, nx - 1]) / dx if nx > 1 else 0.0
                qxn[i, nx] = (
                    h[i, nx - 1] ** (5.0 / 3.0) * np.sqrt(max(sl, s_min)) / manning[i, nx - 1]
                )
            elif bc[1] == 2:
                hb = h[i, nx - 1]
                qxn[i, nx] = overfall_q(hb, 0.5 * (qx[i, nx - 1] + qx[i, nx]) / max(hb, H_DRY))
        for j in range(nx):
            qyn[0, j] = 0.0
            qyn[ny, j] = 0.0
            if bc[2] == 1 and h[0, j] > H_DRY:
                sl = (z[1, j] - z[0, j]) / dy if ny > 1 else 0.0
                qyn[0, j] = -(h[0, j] ** (5.0 / 3.0)) * np.sqrt(max(sl, s_min)) / manning[0, j]
            elif bc[2] == 2:
                qyn[0, j] = -overfall_q(h[0, j], -0.5 * (qy[0, j] + qy[1, j]) / max(h[0, j], H_DRY))
            if bc[3] == 1 and h[ny - 1, j] > H_DRY:
                sl = (z[ny - 2, j] - z[ny - 1, j]) / dy if ny > 1 else 0.0
                qyn[ny, j] = (
                    h[ny - 1, j] ** (5.0 / 3.0) * np.sqrt(max(sl, s_min)) / manning[ny - 1, j]
                )
            elif bc[3] == 2:
                hb = h[ny - 1, j]
                qyn[ny, j] = overfall_q(hb, 0.5 * (qy[ny - 1, j] + qy[ny, j]) / max(hb, H_DRY))
        # positivity: scale each cell's outgoing fluxes to the water it has
        for i in range(ny):
            for j in range(nx):
                out_v = (
                    max(qxn[i, j + 1], 0.0) * dy
                    + max(-qxn[i, j], 0.0) * dy
                    + max(qyn[i + 1, j], 0.0) * dx
                    + max(-qyn[i, j], 0.0) * dx
                ) * dt
                avail = (h[i, j] + max(rain[i, j] - infiltration, 0.0) * dt) * area
                scale[i, j] = 1.0 if out_v <= avail or out_v == 0.0 else avail / out_v
        for i in range(ny):
            for j in range(nx + 1):
                q = qxn[i, j]
                if q > 0.0 and j > 0:
                    qxn[i, j] = q * scale[i, j - 1]
                elif q < 0.0 and j < nx:
                    qxn[i, j] = q * scale[i, j]
        for i in range(ny + 1):
            for j in range(nx):
                q = qyn[i, j]
                if q > 0.0 and i > 0:
                    qyn[i, j] = q * scale[i - 1, j]
                elif q < 0.0 and i < ny:
                    qyn[i, j] = q * scale[i, j]
        # continuity
        hmax = 0.0
        rsum = 0.0
        for i in range(ny):
            for j in range(nx):
                div = (qxn[i, j + 1] - qxn[i, j]) * idx + (qyn[i + 1, j] - qyn[i, j]) * idy
                hn = h[i, j] + dt * (rain[i, j] - div)
                rsum += rain[i, j]
                if infiltration > 0.0 and hn > 0.0:
                    loss = min(hn, infiltration * dt)
                    hn -= loss
                    infil += loss * area
                hn = max(hn, 0.0)
                h[i, j] = hn
                h13[i, j] = fast_cbrt(hn) if hn > H_DRY else 0.0
                if hn > hmax:
                    hmax = hn
        rain_in += rsum * dt * area
        for i in range(ny):
            outflow += (qxn[i, nx] - qxn[i, 0]) * dy * dt
        for j in range(nx):
            outflow += (qyn[ny, j] - qyn[0, j]) * dx * dt
        qx, qxn = qxn, qx
        qy, qyn = qyn, qy
        vmax = vmax_new
        t += dt
        steps += 1
        if abs(t - out_times[k_out]) < 1e-9:
            for i in range(ny):
                for j in range(nx):
                    depth_out[k_out, i, j] = h[i, j]
                    if h[i, j] > 10.0 * H_DRY:
                        vx_out[k_out, i, j] = 0.5 * (qx[i, j] + qx[i, j + 1]) / h[i, j]
                        vy_out[k_out, i, j] = 0.5 * (qy[i, j] + qy[i + 1, j]) / h[i, j]
                    else:
                        vx_out[k_out, i, j] = 0.0
                        vy_out[k_out, i, j] = 0.0
            k_out += 1
    budget[0] = rain_in
    budget[1] = infil
    budget[2] = outflow
    budget[3] = storage0
    budget[4] = h.sum() * area
    return steps
