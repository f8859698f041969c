# ruff: noqa: E501, E701, B905, F841, UP031, E702, E741  (the outside tester's code, kept as written)
"""Independent bench simulator of the exhaust LVVA valve (attack19c).

Physics from plant/exhaust.yaml and the README only (no project code imported).
  m dv/dt = kf(x) i - A p_dif - F_fric - F_seal + F_extra + F_seat
  L di/dt = u - (R + R0) i - kb v               (u = the drive's output voltage)
Drive: current PI at 15 kHz, voltage computed at one tick applied from the next, 60 V clip.
Position loop at 5 kHz on encoder counts (PID + accel and gas feed-forward), declared params.
Logging at 10 kHz: encoder floor(x/1um), i + noise, u = mean over the sample interval centred
on the sample instant + noise, x_ref, p_dif + noise.

usage: python bench.py CASE SEED OUT.csv   (CASE as in cases.py)
"""
import math
import random
import sys

DECL = dict(m=0.224, R=6.3, L=1.6e-3, kf=26.6, R0=0.2, A=4.91e-4, mu=0.05, DB=0.008, wp=0.002,
            Fs=0.3, Fd=0.25, a1=12.0, kc=2.0e6, cc=500.0, stop=0.0095)


def simulate(truth, seed, out, T=0.5, noise=(0.005, 0.05, 300.0)):
    rnd = random.Random(seed)
    p = dict(DECL)
    p.update(truth.get('params', {}))
    fx = truth.get('fx', {})
    ni, nu, npr = truth.get('noise', noise)
    m, R, L, kf, R0, A = p['m'], p['R'], p['L'], p['kf'], p['R0'], p['A']
    kb = p.get('kb', kf)
    seal_area = math.pi * p['DB'] * p['wp']
    c_visc = p.get('c_visc', 0.0)
    fc_extra = p.get('fc_extra', 0.0)
    k_spring = p.get('k_spring', 0.0)
    # outside effects
    lugre = fx.get('lugre')      # dict sigma0, sigma1, sigma2, Fc, Fs, vs (replaces dry friction)
    dahl = fx.get('dahl')        # dict sigma0, Fc (replaces dry friction)
    k3 = fx.get('cubic', 0.0)    # N/m^3
    pw = fx.get('piecewise')     # (x1, k)
    eddy = fx.get('eddy')        # (coupling k, tau2 [s])
    dead = fx.get('dead', 0.0)   # current-sensor dead time [s]
    interp = fx.get('interp')    # (amplitude m, period m)
    rdrift = fx.get('rdrift', 0.0)  # relative R rise over the record (linear in time)
    backlash = fx.get('backlash')  # (gap m, coil mass share)
    ripple = fx.get('ripple')    # (amplitude N, period m, phase)
    dm = DECL
    dt = 1.0 / 60000.0
    n = int(round(T / dt))
    # eddy: secondary with L2 = L, M = k L, R2 = L2 / tau2
    if eddy:
        kk, tau2 = eddy
        L2 = L
        M = kk * L
        R2 = L2 / tau2
        det = L * L2 - M * M
    # backlash: coil (m1) and valve (m2) coupled with a gap
    if backlash:
        gap, share = backlash
        m1 = m * share
        m2 = m - m1
        kg, cg = 5.0e6, 300.0
    Pper = 0.1
    t_open = 0.01
    Tr, Th = 0.012, 0.028
    lift = 0.006
    P0s = [50000.0 * (1.0 + 0.1 * (rnd.random() * 2 - 1)) for _ in range(int(T / Pper) + 2)]

    def xref_of(t):
        c = int(t // Pper)
        tc = t - c * Pper - t_open
        if tc < 0:
            return 0.0, 0.0, 0.0, False
        if tc < Tr:
            w = math.pi / Tr
            return (lift * (1 - math.cos(w * tc)) / 2, lift * w * math.sin(w * tc) / 2,
                    lift * w * w * math.cos(w * tc) / 2, True)
        if tc < Tr + Th:
            return lift, 0.0, 0.0, True
        if tc < 2 * Tr + Th:
            s = tc - Tr - Th
            w = math.pi / Tr
            return (lift * (1 + math.cos(w * s)) / 2 - 2e-5 * s / Tr, -lift * w * math.sin(w * s) / 2,
                    -lift * w * w * math.cos(w * s) / 2, True)
        return -2e-5, 0.0, 0.0, False

    def pdif_of(t, x):
        c = int(t // Pper)
        tc = t - c * Pper - t_open
        P0 = P0s[c]
        if tc < 0:  # closed, before opening: cylinder pressure building to P0
            frac = (t - c * Pper) / t_open
            return P0 * (0.6 + 0.4 * frac)
        xe = max(x, 0.0)
        if tc < 2 * Tr + Th + 0.002:
            return P0 * (0.15 + 0.85 * math.exp(-xe / 0.0008)) * math.exp(-tc / 0.02)
        return P0 * 0.15 * math.exp(-tc / 0.02) + 0.6 * P0s[c + 1] * (tc - 2 * Tr - Th) / (Pper - t_open - 2 * Tr - Th)

    # state: x, v, i, i2, z, x2, v2
    S = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # start pressed on the seat
    u_app = 0.0
    u_next = 0.0
    integ_i = 0.0
    integ_x = 0.0
    i_cmd = 0.0
    v_est = 0.0
    x_enc_prev = 0.0
    pd_meas = 0.0
    nd = int(round(dead / dt))
    ibuf = [0.0] * (nd + 1)
    rows = []
    ulog = []
    R_now = R

    def seat_force(x, v):
        f = 0.0
        if x < 0:
            f = -p['kc'] * x - p['cc'] * v
            if f < 0:
                f = 0.0
        elif x > p['stop']:
            f = -p['kc'] * (x - p['stop']) - p['cc'] * v
            if f > 0:
                f = 0.0
        return f

    def deriv(S, u, pd, Rn):
        x, v, i, i2, z, x2, v2 = S
        # electrical
        emf = kb * v
        if eddy:
            # L di + M di2 = u - (Rn+R0) i - emf ; M di + L2 di2 = -R2 i2
            a = u - (Rn + R0) * i - emf
            b = -R2 * i2
            di = (L2 * a - M * b) / det
            di2 = (L * b - M * a) / det
        else:
            di = (u - (Rn + R0) * i - emf) / L
            di2 = 0.0
        F = kf * i
        if ripple:
            F += ripple[0] * math.sin(2 * math.pi * x / ripple[1] + ripple[2])
        # friction on the moving part
        xv, vv = (x2, v2) if backlash else (x, v)
        dz = 0.0
        Fseal = p['mu'] * pd * seal_area
        if lugre:
            g = lugre['Fc'] + (lugre['Fs'] - lugre['Fc']) * math.exp(-(v / lugre['vs']) ** 2)
            dz = v - lugre['sigma0'] * abs(v) * z / g
            Ff = lugre['sigma0'] * z + lugre['sigma1'] * dz + lugre['sigma2'] * v
            Ff += (Fseal + fc_extra) * math.tanh(v / 1e-4)
        elif dahl:
            dz = v * (1 - dahl['sigma0'] * z * (1 if v > 0 else -1) / dahl['Fc'])
            Ff = dahl['sigma0'] * z + (Fseal + fc_extra) * math.tanh(v / 1e-4)
        else:
            dry = p['Fd'] + (p['Fs'] - p['Fd']) * math.exp(-p['a1'] * abs(vv)) + Fseal + fc_extra
            Ff = dry * math.tanh(vv / 1e-4)
        Fext = -c_visc * vv - k_spring * xv - k3 * xv ** 3
        if pw and xv > pw[0]:
            Fext -= pw[1] * (xv - pw[0])
        Fgas = -A * pd
        if backlash:
            d = x - x2
            if d > gap:
                fc = kg * (d - gap) + cg * (v - v2)
            elif d < -gap:
                fc = kg * (d + gap) + cg * (v - v2)
            else:
                fc = 0.0
            a1 = (F - fc) / m1
            a2 = (fc - Ff + Fext + Fgas + seat_force(x2, v2)) / m2
            return [v, a1, di, di2, 0.0, v2, a2]
        acc = (F - Ff + Fext + Fgas + seat_force(x, v)) / m
        return [v, acc, di, di2, dz, 0.0, 0.0]

    # settle the initial seat dent approx
    for k in range(n + 7):
        t = k * dt
        xr, vr, ar, active = xref_of(t)
        xtrue = S[5] if backlash else S[0]
        pd = pdif_of(t, xtrue)
        if rdrift:
            R_now = R * (1 + rdrift * t / T)
        # sensors at this instant
        ibuf.append(S[2])
        ibuf.pop(0)
        i_sens_true = ibuf[0]
        if k % 4 == 0:  # current loop tick, 15 kHz
            u_app = u_next
            i_m = i_sens_true + rnd.gauss(0, ni)
            e = i_cmd - i_m
            integ_i += e * 4 * dt
            uc = 10.05 * e + 40840.0 * integ_i
            if uc > 60:
                uc = 60.0
                integ_i -= e * 4 * dt
            elif uc < -60:
                uc = -60.0
                integ_i -= e * 4 * dt
            u_next = uc
        if k % 12 == 0:  # position loop, 5 kHz
            xe = S[0]
            if interp:
                xe = xe + interp[0] * math.sin(2 * math.pi * xe / interp[1])
            x_enc = math.floor(xe / 1e-6 + 1e-9) * 1e-6
            vraw = (x_enc - x_enc_prev) / (12 * dt)
            x_enc_prev = x_enc
            al = 1 - math.exp(-2 * math.pi * 1000 * 12 * dt)
            v_est += al * (vraw - v_est)
            pm = pd + rnd.gauss(0, npr)
            if active:
                err = xr - x_enc
                integ_x += err * 12 * dt
                Ffb = 88400.0 * err + 197.0 * (vr - v_est) + 5.5e6 * integ_x
                ic = (dm['m'] * ar + Ffb + dm['A'] * pm) / dm['kf']
            else:
                integ_x = 0.0
                ic = -0.3
            i_cmd = max(-15.0, min(15.0, ic))
        if k % 6 == 0:  # logging instant, 10 kHz
            xe = S[0]
            if interp:
                xe = xe + interp[0] * math.sin(2 * math.pi * xe / interp[1])
            x_log = math.floor(xe / 1e-6 + 1e-9)
            rows.append([t, x_log, i_sens_true + rnd.gauss(0, ni), None, xr, pd + rnd.gauss(0, npr)])
        ulog.append(u_app)
        # RK4 step with u held
        k1 = deriv(S, u_app, pd, R_now)
        S2 = [s + 0.5 * dt * d for s, d in zip(S, k1)]
        k2 = deriv(S2, u_app, pd, R_now)
        S3 = [s + 0.5 * dt * d for s, d in zip(S, k2)]
        k3_ = deriv(S3, u_app, pd, R_now)
        S4 = [s + dt * d for s, d in zip(S, k3_)]
        k4 = deriv(S4, u_app, pd, R_now)
        S = [s + dt / 6 * (a + 2 * b + 2 * c + d) for s, a, b, c, d in zip(S, k1, k2, k3_, k4)]
    # voltage: mean over the 6 steps centred on each sample instant (steps k-3 .. k+2)
    for j, r in enumerate(rows):
        k = j * 6
        lo, hi = max(0, k - 3), k + 3
        seg = ulog[lo:hi]
        r[3] = sum(seg) / len(seg) + rnd.gauss(0, nu)
    rows = [r for r in rows if r[0] <= T + 1e-12]
    with open(out, 'w') as f:
        f.write('# attack19c bench, seed %d\n' % seed)
        f.write('t,x,i,u,x_ref,p_dif\n')
        for r in rows:
            f.write('%.7f,%.6e,%.6f,%.5f,%.6e,%.2f\n' % (r[0], r[1] * 1e-6, r[2], r[3], r[4], r[5]))
    return len(rows)


if __name__ == '__main__':
    import cases  # run as a script from its folder
    case, seed, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    truth = cases.CASES[case]
    print(simulate(truth, seed, out))
