# ruff: noqa: E501, E701, E702, E401, I001, SIM905, B905  (the outside tester's code, kept as written)
"""An outside tester's voice-coil-actuator simulator (helper-34, issue 19; first principles,
no lvvactl code), kept as it was written.

States: x [m], v [m/s], i [A] coil current, i2 [A] secondary (eddy) circuit current,
zh play-operator state (magnetic hysteresis), plus sensor filter states.
Electrical:  L di/dt + M di2/dt = u - R i - kb(t) v
             M di/dt + L2 di2/dt = -R2 i2            (only if eddy on)
Mechanical:  m a = kf(t) i - c v - Fc tanh(v/v0) - k (x-xk) - F0 - k3 (x-xk)^3 - H zh(i)
Drive: PI current loop (20 kHz, ZOH voltage, supply clip +-60 V) under a PD position loop
with a multisine reference and a band-limited current dither.
Sensors: encoder floor(x/res)*res (gain, offset), current ADC 12 bit over +-20 A with white
or AR(1) noise, gain, offset, optional first-order lag, INL, offset drift; voltage = mean
over the sample window (+noise).  RK4 at 10 us, record at fs (10 kHz).
"""
import math, json, sys
import numpy as np

BASE = dict(R0=0.2, m=0.224, R=6.3, L=1.6e-3, kf=26.6, kb=None, c=0.0, Fc=0.0, v0=2e-3, k=0.0, xk=3.5e-3,
            F0=0.0, k3=0.0, H=0.0, hw=0.5, kf_drift=0.0, eddy=False, M=0.0, L2=0.0, R2=1.0,
            ig=1.0, io=0.0, io_drift=0.0, i_lag=0.0, i_inl=0.0, xg=1.0, xo=0.0,
            i_noise=0.01, i_rho=0.0, x_noise_ar=0.0, x_rho=0.0, u_noise=0.02, u_delay=0,
            fs=10000.0, T=2.0, res=1e-6, seed=0, dither=0.6)


def simulate(p):
    P = dict(BASE); P.update(p)
    rng = np.random.default_rng(P['seed'])
    m, R, L, kf0 = P['m'], P['R'] + P['R0'], P['L'], P['kf']  # R0: drive's own series resistance (u is the drive's voltage)
    kb0 = P['kb'] if P['kb'] is not None else kf0
    c, Fc, v0, k, xk, F0, k3, H, hw = (P[n] for n in 'c Fc v0 k xk F0 k3 H hw'.split())
    eddy, M, L2, R2 = P['eddy'], P['M'], P['L2'], P['R2']
    dt = 1e-5
    fs = P['fs']; nrec = int(round(P['T'] * fs)); sub = int(round(1 / (fs * dt)))
    ctrl_every = 5  # 20 kHz
    nsteps = nrec * sub
    # reference
    ph = rng.uniform(0, 2 * math.pi, 4)
    f = [2.0 + rng.uniform(0, 1), 7.0 + rng.uniform(0, 2), 19 + rng.uniform(0, 4), 43 + rng.uniform(0, 6)]
    A = [1.5e-3, 0.7e-3, 0.3e-3, 0.12e-3]
    # dither: band-limited noise at the control rate (one-pole 300 Hz)
    nctrl = nsteps // ctrl_every + 2
    w = rng.standard_normal(nctrl)
    a_d = math.exp(-2 * math.pi * 300 / 20000.0)
    dith = np.zeros(nctrl); s = 0.0
    for j in range(nctrl):
        s = a_d * s + math.sqrt(1 - a_d * a_d) * w[j]; dith[j] = s
    dith *= P['dither']
    x, v, i, i2 = 3.5e-3, 0.0, 0.0, 0.0
    zh = 0.0
    u = 0.0; integ = 0.0; xf = x; vf = 0.0
    Kx, Kd = 830.0, 3.7
    Kp, Ki = 10.05, 40840.0
    T = P['T']
    det = L * L2 - M * M if eddy else L

    def deriv(x, v, i, i2, u, t):
        kf = kf0 * (1 - P['kf_drift'] * t / T)
        kb = kb0 * (1 - P['kf_drift'] * t / T)
        if eddy:
            e1 = u - R * i - kb * v; e2 = -R2 * i2
            di = (L2 * e1 - M * e2) / det; di2 = (L * e2 - M * e1) / det
        else:
            di = (u - R * i - kb * v) / L; di2 = 0.0
        d = x - xk
        F = kf * i - c * v - Fc * math.tanh(v / v0) - k * d - F0 - k3 * d * d * d - H * zh
        return v, F / m, di, di2

    tr = np.zeros(nsteps + 1); xs = np.zeros(nsteps + 1); is_ = np.zeros(nsteps + 1); us = np.zeros(nsteps + 1)
    t = 0.0
    for n in range(nsteps):
        if n % ctrl_every == 0:
            # position loop on a measured-ish position (quantised), filtered velocity
            xm = math.floor(x / 1e-6) * 1e-6
            vf = 0.8 * vf + 0.2 * (xm - xf) / (ctrl_every * dt); xf = xm
            xr = 3.5e-3 + sum(A[q] * math.sin(2 * math.pi * f[q] * t + ph[q]) for q in range(4))
            vr = sum(A[q] * 2 * math.pi * f[q] * math.cos(2 * math.pi * f[q] * t + ph[q]) for q in range(4))
            icmd = (Kx * (xr - xm) + Kd * (vr - vf)) + dith[n // ctrl_every]
            icmd = max(-15.0, min(15.0, icmd))
            e = icmd - i
            integ += Ki * e * ctrl_every * dt
            integ = max(-60, min(60, integ))
            u = max(-60.0, min(60.0, Kp * e + integ))
        # play operator (hysteresis of the force on the current)
        if H:
            if i - zh > hw: zh = i - hw
            elif i - zh < -hw: zh = i + hw
        k1 = deriv(x, v, i, i2, u, t)
        k2 = deriv(x + .5 * dt * k1[0], v + .5 * dt * k1[1], i + .5 * dt * k1[2], i2 + .5 * dt * k1[3], u, t + .5 * dt)
        k3_ = deriv(x + .5 * dt * k2[0], v + .5 * dt * k2[1], i + .5 * dt * k2[2], i2 + .5 * dt * k2[3], u, t + .5 * dt)
        k4 = deriv(x + dt * k3_[0], v + dt * k3_[1], i + dt * k3_[2], i2 + dt * k3_[3], u, t + dt)
        x += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3_[0] + k4[0])
        v += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3_[1] + k4[1])
        i += dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3_[2] + k4[2])
        i2 += dt / 6 * (k1[3] + 2 * k2[3] + 2 * k3_[3] + k4[3])
        t += dt
        xs[n + 1] = x; is_[n + 1] = i; us[n] = u; tr[n + 1] = t
    us[nsteps] = u
    # record: sample instants k*sub (k = 1..nrec-1 to have the full window)
    idx = np.arange(1, nrec) * sub
    tt = tr[idx]
    xtrue = xs[idx]; itrue = is_[idx]
    # voltage: mean over the window centred on the instant (u held over [n, n+1) is us[n])
    h = sub // 2
    cs = np.concatenate([[0], np.cumsum(us)])
    um = (cs[np.minimum(idx + h, nsteps)] - cs[idx - h]) / (2 * h)
    # current sensor
    im = itrue.copy()
    if P['i_lag'] > 0:  # first-order lag, exact at the sim step then sampled
        a = math.exp(-dt / P['i_lag']); y = np.zeros(nsteps + 1); yy = 0.0
        for n in range(nsteps + 1):
            yy = a * yy + (1 - a) * is_[n]; y[n] = yy
        im = y[idx]
    im = P['ig'] * im + P['io'] + P['io_drift'] * tt / T + P['i_inl'] * np.sin(math.pi * im / 5.0)
    nz = rng.standard_normal(len(tt))
    if P['i_rho'] > 0:
        r = P['i_rho']; e = np.zeros(len(tt)); s = 0.0
        for q in range(len(tt)):
            s = r * s + math.sqrt(1 - r * r) * nz[q]; e[q] = s
        nz = e
    im = im + P['i_noise'] * nz
    if P.get("i_q", True): im = np.round(im / (40 / 4096)) * (40 / 4096)
    # encoder
    xm = xtrue.copy()
    if P['x_noise_ar'] > 0:
        r = P['x_rho']; z = rng.standard_normal(len(tt)); e = np.zeros(len(tt)); s = 0.0
        for q in range(len(tt)):
            s = r * s + math.sqrt(1 - r * r) * z[q]; e[q] = s
        xm = xm + P['x_noise_ar'] * e
    xm = P['xg'] * np.floor(xm / P['res']) * P['res'] + P['xo']
    um = um + P['u_noise'] * rng.standard_normal(len(tt))
    if P['u_delay']:
        um = np.concatenate([np.full(P['u_delay'], um[0]), um[:-P['u_delay']]])
    return tt - tt[0], xm, im, um, dict(xmin=float(xtrue.min()), xmax=float(xtrue.max()),
                                         imax=float(np.abs(itrue).max()), umax=float(np.abs(um).max()))


def write(path, tt, xm, im, um):
    with open(path, 'w') as fh:
        fh.write('t,x,i,u\n')
        for a, b, c_, d in zip(tt, xm, im, um):
            fh.write(f'{a:.7f},{b:.7e},{c_:.6f},{d:.5f}\n')


if __name__ == '__main__':
    p = json.loads(sys.argv[2]); tt, xm, im, um, info = simulate(p)
    write(sys.argv[1], tt, xm, im, um); print(json.dumps(info))
