"""Self-validation of sim.py: step halving, energy conservation of the integrator,
small-signal response vs an independently built exact-discretisation linear model."""
import math, sys, json, numpy as np, scipy.linalg as sl
import sim

PARAMS = sys.argv[1] if len(sys.argv) > 1 else '/work/main/problems/sun2018.yaml'
G4 = [-3372.3914980600393, -36.998505913171236, 4125.442808245, 40.19103897943412]
TAU = 0.005
rig = sim.Rig(PARAMS)
nb = rig.nb
kp = np.array(G4[0::2]); kd = np.array(G4[1::2])
rep = {}

def linear_discrete(rig, kp, kd, tau):
    """Exact ZOH of balls + PD3 servo; derivative kick at sample instants; backward-Euler
    filtered difference; delay D. State: [xc(2nb+2), zprev(nb), v(nb), u, rho]."""
    T = rig.T; n = 2 * nb + 2
    Ac = np.zeros((n, n)); Bc = np.zeros(n)
    for j in range(nb):
        Ac[j, nb + j] = 1; Ac[nb + j, j] = rig.a[j]; Ac[nb + j, nb + j] = -rig.c[j] / rig.m[j]
        Ac[nb + j, 2 * nb] = rig.b[j]
    Ac[2 * nb, 2 * nb + 1] = 1
    Ac[2 * nb + 1, 2 * nb] = -rig.kp3 / rig.J; Ac[2 * nb + 1, 2 * nb + 1] = -rig.kd3 / rig.J
    Bc[2 * nb + 1] = rig.kp3 / rig.J
    M = np.zeros((n + 1, n + 1)); M[:n, :n] = Ac; M[:n, n] = Bc
    E = sl.expm(M * T); Phi = E[:n, :n]; Gam = E[:n, n]
    gk = rig.kd3 / rig.J if rig.deriv_on_error else 0.0
    N = n + 2 * nb + 2
    iz = slice(n, n + nb); iv = slice(n + nb, n + 2 * nb); iu = n + 2 * nb; ir = n + 2 * nb + 1
    # z_k = Cz x ; v_k = (tau v + z - zprev)/(tau+T); u_k = -(kp z + kd v)
    Cz = np.zeros((nb, N)); Cz[:, :nb] = np.eye(nb)
    Vk = np.zeros((nb, N)); Vk[:, iv] = tau * np.eye(nb); Vk += Cz; Vk[:, iz] -= np.eye(nb); Vk /= (tau + T)
    Uk = -(kp @ Cz + kd @ Vk)
    if rig.D == 1:
        Rk = np.zeros(N); Rk[iu] = 1
    else:
        Rk = Uk.copy()
    Xp = np.zeros((n, N)); Xp[:, :n] = np.eye(n)
    ek = np.zeros(N); ek = Rk.copy(); ek[ir] -= 1
    Xp[2 * nb + 1] += gk * ek
    A = np.zeros((N, N))
    A[:n] = Phi @ Xp + np.outer(Gam, Rk)
    A[iz] = Cz; A[iv] = Vk; A[iu] = Uk; A[ir] = Rk
    return A

A = linear_discrete(rig, kp, kd, TAU)
mu = np.linalg.eigvals(A)
s = np.log(mu.astype(complex)) / rig.T
s = s[np.argsort(-s.real)]
rep['discrete_poles_equiv_1_s'] = [[float(x.real), float(x.imag)] for x in s[:8]]
rep['decay_rate_discrete'] = float(-s[0].real)
print('dominant discrete-equivalent poles', s[:6])

# --- small-signal nonlinear vs linear: reference step of 0.01 um on ball 0, no quantisation, no speed limit hit
for amp in (1e-8, 1e-7):
    out = sim.simulate(rig, kp[:, None], kd[:, None], TAU, kind=['reference'], ball=[0], mag=[amp],
                       duration=0.4, t_dist=0.0, substeps=8, quantise=False, record=True)
    tr = out['trace']; zs = tr['z']  # (nsamp, nb)
    # linear: same disturbance; reference enters u as +kp r
    Nst = A.shape[0]; x = np.zeros(Nst)
    n = 2 * nb + 2; iu = n + 2 * nb
    Bref = np.zeros(Nst)
    # r contributes +kp_0*amp to u_k each sample; propagate via the same structure:
    # easiest: re-simulate linear with explicit loop
    T = rig.T; zl = []
    xc = np.zeros(n); zprev = None; v = np.zeros(nb); pend = 0.0; rho = 0.0
    Ac_full = None
    M = np.zeros((n + 1, n + 1))
    for j in range(nb):
        M[j, nb + j] = 1; M[nb + j, j] = rig.a[j]; M[nb + j, 2 * nb] = rig.b[j]
    M[2 * nb, 2 * nb + 1] = 1; M[2 * nb + 1, 2 * nb] = -rig.kp3 / rig.J; M[2 * nb + 1, 2 * nb + 1] = -rig.kd3 / rig.J
    M[2 * nb + 1, n] = rig.kp3 / rig.J
    E = sl.expm(M * T); Phi = E[:n, :n]; Gam = E[:n, n]
    r = np.zeros(nb); r[0] = amp
    for k in range(len(zs)):
        z = xc[:nb].copy(); zl.append(z)
        if zprev is None: zprev = z
        v = (TAU * v + z - zprev) / (TAU + T); zprev = z
        u = -np.sum(kp * (z - r) + kd * v)
        newr = pend if rig.D == 1 else u; pend = u
        xc[2 * nb + 1] += rig.kd3 / rig.J * (newr - rho); rho = newr
        xc = Phi @ xc + Gam * rho
    zl = np.array(zl)
    err = np.max(np.abs(zs - zl)) / np.max(np.abs(zl))
    print('amp', amp, 'max |z| lin', np.max(np.abs(zl)), 'rel err nonlinear vs linear', err)
    rep['small_signal_rel_err_amp_%g' % amp] = float(err)
    # decay rate fit from the linear-like nonlinear response: envelope of |z| after 0.1 s
    t = tr['t']
    env = np.abs(zs[:, 0] - zs[-1, 0])
    sel = (t > 0.1) & (t < 0.35)
    # fit log of peak envelope
    from scipy.signal import argrelmax
    pk = argrelmax(env)[0]; pk = pk[sel[pk]]
    if len(pk) > 3:
        slope = np.polyfit(t[pk], np.log(env[pk]), 1)[0]
        print('fitted decay of nonlinear small-signal response', -slope)
        rep['fitted_decay_amp_%g' % amp] = float(-slope)

# --- step halving: no quantisation, 5 um reference step on ball 1, compare trajectories
res = {}
for ns in (2, 4, 8, 16):
    out = sim.simulate(rig, kp[:, None], kd[:, None], TAU, kind=['reference'], ball=[1], mag=[-5e-6],
                       duration=0.5, t_dist=0.05, substeps=ns, quantise=False, record=True)
    res[ns] = out['trace']['z']
for ns in (2, 4, 8):
    d = np.max(np.abs(res[ns] - res[16]))
    print('substeps', ns, 'max |z - z(16)|', d, 'rel', d / np.max(np.abs(res[16])))
    rep['halving_unquantised_substeps_%d_rel' % ns] = float(d / np.max(np.abs(res[16])))
# with quantisation (chaotic): short-horizon agreement and rest statistics
ph = np.arange(8) / 8 * rig.res
for ns in (2, 4, 8):
    out = sim.simulate(rig, np.repeat(kp[:, None], 8, 1), np.repeat(kd[:, None], 8, 1), TAU,
                       kind=[None] * 8, phase=ph, duration=1.0, substeps=ns)
    print('substeps', ns, 'rest pp um', np.round(out['pp'] * 1e6, 1).tolist(), 'fail', out['fail'].tolist())
    rep['rest_pp_um_substeps_%d' % ns] = (out['pp'] * 1e6).tolist()

# --- energy: open loop, fixed theta, RK4 over 20 ms, E = 1/2 m w^2 + m g z - k s^2/(G - z)
# (s = sin(theta0 + offset): the file's magnet.offset_deg, default 0)
j = 0; m = rig.m[j]; k = rig.k[j]; Gj = rig.G[j]; s2 = math.sin(rig.theta0 + rig.offset) ** 2; g = rig.g
def f(y):
    z, w = y; return np.array([w, (k * s2 / (Gj - z) ** 2 - m * g) / m])
for h in (2.5e-5, 1.25e-5):
    y = np.array([1e-5, 0.0]); E0 = 0.5 * m * y[1] ** 2 + m * g * y[0] - k * s2 / (Gj - y[0])
    for i in range(int(0.02 / h)):
        k1 = f(y); k2 = f(y + h / 2 * k1); k3 = f(y + h / 2 * k2); k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    E1 = 0.5 * m * y[1] ** 2 + m * g * y[0] - k * s2 / (Gj - y[0])
    print('energy h', h, 'z end', y[0], 'dE/|E scale|', (E1 - E0) / (m * g * abs(y[0])))
    rep['energy_rel_drift_h_%g' % h] = float((E1 - E0) / (m * g * abs(y[0])))
json.dump(rep, open('/work/indep/validation.json', 'w'), indent=1)
