# ruff: noqa  (helper-37's generator, kept as it wrote it)
#!/usr/bin/env python3
"""h37's own record generator (first principles, no repo code).

Moving mass on a voice coil:
    m a = kf i - c v - F_fric(x, v, z) - F_contact(x, v) + F_extra
    L di/dt = u - (R1 + R0) i - kb v          (eq. 4: coil plus drive resistance)
Drive: PI current loop at 20 kHz (ZOH voltage), commanded by a PD position loop with
feed-forward following a reference that either never rests (1-7 mm multisine) or has seated
stretches (current pushed into the seat).  Sim RK4 at 10 us (reference exact at every stage), logged at 10 kHz.
Loggers: encoder floor-quantised at 1 um; current and voltage loggers with their own white
(or AR(1)) noise and optional quantisation, offset drift or cubic nonlinearity.

usage: gen.py OUT.csv --seed N [--rest] [--T 4] [--effect NAME] ...
"""
import argparse
import numpy as np
from numba import njit

M, KF, KB, R1, R0, L = 0.224, 26.6, 26.6, 6.3, 0.2, 1.6e-3
KC, CC = 2.0e6, 500.0          # seat contact, as the declared file
STOP = 0.0095


@njit(cache=True)
def deriv(x, v, i, integ, z, xr, vr, ar, w, m, kf, kb, rtot, ind, visc, coul0, coul_slope,
          dahl_F, dahl_sig, pos_bump, kp_i, ki_i):
    """The continuous-time plant and drive: returns (dx, dv, di, dinteg, dz, u)."""
    wn = 2 * np.pi * 60.0
    # position loop (true x, as the drive's encoder) with feed-forward, blended to a seat push
    icmd = (m * ar + m * (wn * wn * (xr - x) + 2 * 0.7 * wn * (vr - v))) / kf
    icmd = (1.0 - w) * icmd + w * (-0.6)
    icmd = min(max(icmd, -15.0), 15.0)
    err = icmd - i
    u = kp_i * err + ki_i * integ          # continuous PI current loop (the drive)
    u = min(max(u, -60.0), 60.0)
    fc = 0.0
    if x < 0.0:
        fc = max(-KC * x - CC * v, 0.0)
    elif x > STOP:
        fc = min(-KC * (x - STOP) - CC * v, 0.0)
    ff = visc * v
    if coul0 != 0.0 or coul_slope != 0.0:
        ff += (coul0 + coul_slope * x) * np.tanh(v / 2e-4)
    dz = 0.0
    if dahl_F != 0.0:
        # Dahl hysteresis: dz/dt = sig*v*(1 - z*sign(v)/F); the force is z
        sv = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
        dz = dahl_sig * v * (1.0 - z * sv / dahl_F)
        ff += z
    fb = 0.0
    if pos_bump != 0.0:
        fb = -pos_bump * np.exp(-((x - 0.004) / 0.0005) ** 2) * np.tanh(v / 2e-4)
    a = (kf * i - ff + fc + fb) / m
    di = (u - rtot * i - kb * v) / ind
    return v, a, di, err, dz, u


@njit(cache=True)
def sim(xref, vref, aref, rest_mask, fs_log, nsub, m, kf, kb, rtot, ind, visc,
        coul0, coul_slope, dahl_F, dahl_sig, pos_bump, drive_noise, seed, kp_i=10.05, ki_i=40840.0):
    """RK4 with nsub steps per log interval; the reference given on a grid of half steps
    (2*nsub*n + 1 points), so the command is evaluated exactly at every RK4 stage."""
    n = (xref.size - 1) // (2 * nsub)
    h = 1.0 / fs_log / nsub
    x = xref[0]; v = vref[0]; i = m * aref[0] / kf; z = 0.0
    integ = (rtot * i + kb * v) / ki_i
    X = np.empty(n); I = np.empty(n); U = np.empty(n); V = np.empty(n)
    for k in range(n):
        j0 = 2 * k * nsub
        _, _, _, _, _, u0 = deriv(x, v, i, integ, z, xref[j0], vref[j0], aref[j0], rest_mask[j0], m, kf, kb, rtot, ind, visc, coul0, coul_slope, dahl_F, dahl_sig, pos_bump, kp_i, ki_i)
        X[k] = x; I[k] = i; U[k] = u0; V[k] = v
        for s in range(nsub):
            j = j0 + 2 * s
            a1 = deriv(x, v, i, integ, z, xref[j], vref[j], aref[j], rest_mask[j], m, kf, kb, rtot, ind, visc, coul0, coul_slope, dahl_F, dahl_sig, pos_bump, kp_i, ki_i)
            a2 = deriv(x + 0.5 * h * a1[0], v + 0.5 * h * a1[1], i + 0.5 * h * a1[2], integ + 0.5 * h * a1[3],
                       z + 0.5 * h * a1[4], xref[j + 1], vref[j + 1], aref[j + 1], rest_mask[j + 1], m, kf, kb, rtot, ind, visc, coul0, coul_slope, dahl_F, dahl_sig, pos_bump, kp_i, ki_i)
            a3 = deriv(x + 0.5 * h * a2[0], v + 0.5 * h * a2[1], i + 0.5 * h * a2[2], integ + 0.5 * h * a2[3],
                       z + 0.5 * h * a2[4], xref[j + 1], vref[j + 1], aref[j + 1], rest_mask[j + 1], m, kf, kb, rtot, ind, visc, coul0, coul_slope, dahl_F, dahl_sig, pos_bump, kp_i, ki_i)
            a4 = deriv(x + h * a3[0], v + h * a3[1], i + h * a3[2], integ + h * a3[3], z + h * a3[4],
                       xref[j + 2], vref[j + 2], aref[j + 2], rest_mask[j + 2], m, kf, kb, rtot, ind, visc, coul0, coul_slope, dahl_F, dahl_sig, pos_bump, kp_i, ki_i)
            x += h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
            v += h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
            i += h / 6 * (a1[2] + 2 * a2[2] + 2 * a3[2] + a4[2])
            integ += h / 6 * (a1[3] + 2 * a2[3] + 2 * a3[3] + a4[3])
            z += h / 6 * (a1[4] + 2 * a2[4] + 2 * a3[4] + a4[4])
    return X, I, U, V


def reference(t, rest, rng, fscale=1.0):
    T = t[-1]
    f = rng.uniform(0.7, 6.0, 4) * fscale
    ph = rng.uniform(0, 2 * np.pi, 4)
    amp = np.array([1.2, 0.7, 0.4, 0.25]) * 1e-3
    w = 2 * np.pi * f
    xr = 4e-3 + sum(a * np.sin(wi * t + p) for a, wi, p in zip(amp, w, ph))
    vr = sum(a * wi * np.cos(wi * t + p) for a, wi, p in zip(amp, w, ph))
    ar = sum(-a * wi ** 2 * np.sin(wi * t + p) for a, wi, p in zip(amp, w, ph))
    mask = np.zeros(t.size)
    if rest:
        # seated stretches: 0.25 s every 1 s (and the reference ramps to the seat before)
        ph_ = np.mod(t, 1.0)
        # weight 0..1: a 5 ms raised cosine in and out of the seat (a smooth drive voltage)
        mask = 0.5 - 0.5 * np.cos(np.pi * np.clip((ph_ - 0.75) / 0.005, 0, 1))
        mask = np.where(ph_ > 0.9975, 0.5 + 0.5 * np.cos(np.pi * np.clip((ph_ - 0.9975) / 0.0025, 0, 1)), mask)
        # blend the reference down to 0.3 mm just before the seat so it lands gently
        g = np.clip((ph_ - 0.55) / 0.2, 0, 1)
        g = g * g * (3 - 2 * g)
        xr = xr * (1 - g) + 0.0002 * g
        vr = vr * (1 - g); ar = ar * (1 - g)
        # leaving: re-rise from seat
        g2 = np.clip(ph_ / 0.1, 0, 1)
        g2 = g2 * g2 * (3 - 2 * g2)
        xr = 0.0002 + (xr - 0.0002) * g2
        vr = vr * g2; ar = ar * g2
    return xr, vr, ar, mask


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out"); p.add_argument("--seed", type=int, required=True)
    p.add_argument("--T", type=float, default=4.0); p.add_argument("--fs", type=float, default=10000.0)
    p.add_argument("--rest", action="store_true")
    p.add_argument("--fscale", type=float, default=1.0, help="scale the reference frequencies (faster motion, larger currents)")
    p.add_argument("--sig-i", type=float, default=0.01); p.add_argument("--sig-u", type=float, default=0.02)
    p.add_argument("--ar-i", type=float, default=0.0, help="AR(1) pole of the current logger noise")
    p.add_argument("--ar-u", type=float, default=0.0)
    p.add_argument("--q-i", type=float, default=0.0, help="current logger step [A]")
    p.add_argument("--drift-i", type=float, default=0.0, help="current offset drift over the record [A] (random-walk shaped)")
    p.add_argument("--cubic-i", type=float, default=0.0, help="ADC: i_meas = i + c*i^3")
    p.add_argument("--visc", type=float, default=0.0)
    p.add_argument("--coul0", type=float, default=0.0); p.add_argument("--coul-slope", type=float, default=0.0, help="N/m")
    p.add_argument("--dahl", type=float, default=0.0); p.add_argument("--dahl-sig", type=float, default=2e4)
    p.add_argument("--bump", type=float, default=0.0)
    p.add_argument("--mass", type=float, default=M); p.add_argument("--R1", type=float, default=R1)
    p.add_argument("--kp", type=float, default=10.05); p.add_argument("--ki", type=float, default=40840.0)
    a = p.parse_args()
    rng = np.random.default_rng(a.seed)
    n = int(round(a.T * a.fs))
    t = np.arange(n) / a.fs
    NSUB = 10
    tf = np.arange(2 * NSUB * n + 1) / (a.fs * 2 * NSUB)
    xr, vr, ar, mask = reference(tf, a.rest, rng, a.fscale)
    X, I, U, V = sim(xr, vr, ar, mask, a.fs, NSUB, a.mass, KF, KB, a.R1 + R0, L, a.visc,
                     a.coul0, a.coul_slope, a.dahl, a.dahl_sig, a.bump, 0.0, a.seed, a.kp, a.ki)
    x_m = np.floor(X / 1e-6) * 1e-6

    def noise(sig, pole):
        e = rng.standard_normal(n) * sig
        if pole:
            y = np.empty(n); y[0] = e[0] / np.sqrt(1 - pole ** 2)
            for k in range(1, n):
                y[k] = pole * y[k - 1] + e[k]
            e = y * np.sqrt(1 - pole ** 2)   # keep the same RMS
        return e
    i_m = I + a.cubic_i * I ** 3 + noise(a.sig_i, a.ar_i)
    if a.drift_i:
        w = np.cumsum(rng.standard_normal(n)); w -= w[0]; w = w / np.max(np.abs(w)) * a.drift_i
        i_m = i_m + w
    if a.q_i:
        i_m = np.round(i_m / a.q_i) * a.q_i
    u_m = U + noise(a.sig_u, a.ar_u)
    np.savetxt(a.out, np.column_stack([t, x_m, i_m, u_m]), delimiter=",", header="t,x,i,u",
               comments="", fmt=["%.7f", "%.7e", "%.7e", "%.7e"])
    print(f"{a.out}: n={n} x {X.min()*1e3:.3f}..{X.max()*1e3:.3f} mm, |v|max {np.abs(V).max():.3f} m/s, "
          f"i {I.min():.2f}..{I.max():.2f} A, u {U.min():.1f}..{U.max():.1f} V, rest share {mask.mean():.2f}, "
          f"still samples {np.mean(np.diff(x_m)==0):.2f}")


if __name__ == "__main__":
    main()
