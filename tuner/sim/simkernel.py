"""The compiled time loop of :func:`tuner.sim.simulate.simulate` (numba, trials spread over the cores).

``simulate(..., engine="numba")`` (the default ``"auto"`` picks it when numba imports) sets up
the run as the numpy loop does and hands the time loop to :func:`run_compiled`, which advances
every trial through every sample and writes the same state and statistics arrays in place; the
result is assembled by the same code afterwards. The kernel is that loop written per trial:

* the same arithmetic in the same order (fastmath off, numpy's error model: a division by zero
  gives inf, not an exception), so a trajectory agrees with the numpy loop to rounding — in
  practice bit for bit (``tests/test_simkernel.py`` checks 1e-9 m);
* the control law is :func:`tuner.rigside.controllaw.pd_law` itself, compiled, called once per sample on
  each block of trials: the one implementation :class:`tuner.rigside.controller.RigController` runs;
* trials are split into blocks and the blocks into a ``prange`` (dynamic scheduling), so every
  core numba is allowed (``NUMBA_NUM_THREADS`` / ``numba.set_num_threads``; default all) works;
* within a block every step is a loop over the block's trials through contiguous 0-based views,
  with selects instead of branches, so that LLVM makes SIMD loops of them (AVX-512 where the CPU
  has it). A SIMD lane does the same IEEE operation as a scalar register, so this does not change
  a result. The RK4 step is fused into one such loop for the servo (its four stages and the sines of
  the stage angles) and one per ball, so that stage values stay in registers; the sine is
  :func:`tuner.sim.sine.sin_scalar`, a polynomial of plain arithmetic that vectorises (a call of
  libm's ``math.sin`` per trial had been two thirds of the step), and the numpy loop runs the same
  polynomial on arrays (:func:`tuner.sim.sine.sin_array`), so the engines stay bit for bit equal;
* a trial that failed is frozen, as in the numpy loop: its next state is computed and discarded.

The loop runs in chunks of samples, so ``progress`` is called at the same samples as the numpy
loop's and Ctrl-C is seen between chunks. Compiled code is cached on disk (``cache=True``, in
``__pycache__`` beside this file, else numba's user-wide cache dir; with no writable place numba
compiles in memory each process). numba keys its cache on this file's source only; the law lives
in ``controllaw.py`` and the sine in ``sine.py``, so the key here also hashes those files (:func:`_key_cache_on`).
"""
from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange
from numba.extending import register_jitable

from ..rigside.controllaw import compiled_law, trip_reason
from . import sine

__all__ = ["run_compiled", "compile_seconds", "available_threads", "kernel_ready"]

# failure codes of the kernel (turned into SimResult.failure's strings by run_compiled)
OK, STRUCK, LOST, TRIPPED, DIVERGED = 0, 1, 2, 3, 4

# rows of the packed state, ball-major: per ball and trial (bs, (rows, N, M)), per trial (ts, (rows, M))
Z, V, REF, NOFF, FEXT, TSUM, TLO, THI, ZPREV, VF, RF, ZSTOP = range(12)
TH, OM, THREF, FAILT, MAXEXC, MAXW, SAT, MAXZ, TAILV, FSPD, FANG, FCMD, TTR, TTR2, TTRLO, TTRHI, PEND, QINT = range(18)
BALL_ROWS = ((Z, "z"), (V, "v"), (REF, "ref"), (NOFF, "n_off"), (FEXT, "f_ext"), (TSUM, "tail_sum"),
             (TLO, "tail_lo"), (THI, "tail_hi"), (ZSTOP, "z_stop"))
TRIAL_ROWS = ((TH, "th"), (OM, "om"), (THREF, "th_ref"), (MAXEXC, "max_exc"), (MAXW, "max_w"), (SAT, "sat"),
              (MAXZ, "max_z"), (TAILV, "tail_v"), (FSPD, "first_speed"), (FANG, "first_angle"), (FCMD, "first_cmd"),
              (TTR, "tail_tr"), (TTR2, "tail_tr2"), (TTRLO, "tail_tr_lo"), (TTRHI, "tail_tr_hi"))
# disturbance kinds
KIND_CODE = {"reference": 0, "sensor": 1, "force": 2, "impulse": 3}

_COMPILE_SECONDS: list[float] = []
#: samples per kernel call when no progress is reported (0.2 s of rig time at 0.1 ms)
CHUNK = 2000
#: at most this many trial-samples per kernel call: a Ctrl-C or SIGTERM is taken between calls, so a batch of
#: many trials returns more often (50 000 trials: every 100 samples; about 2 s apart on a slow 2-core machine,
#: where 2000 samples took 37 s)
CHUNK_TRIAL_SAMPLES = 5_000_000


def _chunk_ends(n_samples: int, trials: int) -> set[int]:
    """The samples after which a kernel call returns: every CHUNK samples, or fewer so that a call holds at most
    CHUNK_TRIAL_SAMPLES trial-samples (at least 10 samples), and the last."""
    chunk = max(10, min(CHUNK, CHUNK_TRIAL_SAMPLES // max(trials, 1)))
    return set(range(chunk, n_samples, chunk)) | {n_samples}


def _jit(**options):
    """njit with numpy's error model and an on-disk cache, without one when no cache dir is writable."""
    def deco(f):
        try:
            return njit(cache=True, error_model="numpy", **options)(f)
        except RuntimeError:          # numba: "cannot cache function …: no locator available"
            return njit(cache=False, error_model="numpy", **options)(f)
    return deco


def _key_cache_on(dispatcher, *files: Path) -> None:
    """Make ``dispatcher``'s cache stale when any of ``files`` changes (numba only hashes its own file)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_source_stamp"):
        return
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    cache_file._source_stamp = (cache_file._source_stamp, h.hexdigest())


_law = compiled_law()
register_jitable(sine.kernels)       # sin_scalar calls it; still plain Python for the numpy loop
_sin = _jit(inline="always")(sine.sin_scalar)


# The loops below run over the trials of one block through 0-based, contiguous 1-D views (one row of a
# state array, ``x[j, b0:b1]``), with no branch on a trial's data in their bodies (selects instead), so
# that LLVM turns them into SIMD loops; each trial's arithmetic is the numpy loop's, operation for
# operation (IEEE operations give the same result in a SIMD lane as in a scalar register; no fused
# multiply-add without fastmath). The RK4 step is fused: one loop over the trials does the servo's four
# stages (and the sines of the stage angles) and one per ball does the ball's, so that a trial's stage
# values stay in registers instead of going through arrays (the balls depend on the servo only through
# the sines; the servo not on the balls).
@_jit(inline="always")
def _servo_accel(th, om, thr, kp3, kd3, tmax, J):
    """dω = clip(kp3 (θ_ref − θ) − kd3 ω, ±tmax) / J."""
    tq = kp3 * (thr - th) - kd3 * om
    tq = -tmax if tq < -tmax else (tmax if tq > tmax else tq)
    return tq / J


@_jit()
def _servo_rk4(th, om, thr, off, sn, alive, moved, hh, h, h6, kp3, kd3, tmax, J, wmax, th_lo, th_hi):
    """The servo's RK4 step with dθ = ω, dω = clip(kp3 (θ_ref − θ) − kd3 ω, ±tmax) / J, the sines
    sin(θ + offset) of its four stage angles into ``sn`` (4, trials), then the step where ``moved`` and
    alive, and the speed and angle limits (every trial)."""
    for q in range(th.size):
        a = th[q]
        w = om[q]
        r = thr[q]
        o = off[q]
        sn[0, q] = _sin(a + o)
        ka0 = w
        kw0 = _servo_accel(a, w, r, kp3, kd3, tmax, J)
        a1 = a + hh * ka0
        w1 = w + hh * kw0
        sn[1, q] = _sin(a1 + o)
        ka1 = w1
        kw1 = _servo_accel(a1, w1, r, kp3, kd3, tmax, J)
        a2 = a + hh * ka1
        w2 = w + hh * kw1
        sn[2, q] = _sin(a2 + o)
        ka2 = w2
        kw2 = _servo_accel(a2, w2, r, kp3, kd3, tmax, J)
        a3 = a + h * ka2
        w3 = w + h * kw2
        sn[3, q] = _sin(a3 + o)
        ka3 = w3
        kw3 = _servo_accel(a3, w3, r, kp3, kd3, tmax, J)
        na = a + h6 * (ka0 + 2 * ka1 + 2 * ka2 + ka3)
        nw = w + h6 * (kw0 + 2 * kw1 + 2 * kw2 + kw3)
        up = moved and alive[q]
        a = na if up else a
        w = nw if up else w
        w = -wmax if w < -wmax else (wmax if w > wmax else w)
        lo = a < th_lo
        hi = (not lo) and a > th_hi
        w = 0.0 if (lo or hi) else w
        a = th_lo if lo else (th_hi if hi else a)
        th[q] = a
        om[q] = w


@_jit(inline="always")
def _ball_accel(z, v, s, dd, k, m, mg, c, f):
    """dv = (k sin² / gap² − m g − c v + f) / m."""
    gap = dd - z
    lift = k * (s * s) / (gap * gap)
    return (lift - mg - c * v + f) / m


@_jit()
def _ball_rk4(z, v, sn, dd, k, m, mg, c, f, alive, hh, h, h6, zs):
    """One ball's RK4 step, dz = v, dv = (k sin² / gap² − m g − c v + f) / m with the stages' sines ``sn``,
    where alive (a failed trial is frozen); a ball below its stop ``zs`` lands on it (z ← zs, v ← 0)."""
    for q in range(z.size):
        z0 = z[q]
        v0 = v[q]
        ddq = dd[q]
        kq = k[q]
        mq = m[q]
        mgq = mg[q]
        cq = c[q]
        fq = f[q]
        kz0 = v0
        kv0 = _ball_accel(z0, v0, sn[0, q], ddq, kq, mq, mgq, cq, fq)
        z1 = z0 + hh * kz0
        v1 = v0 + hh * kv0
        kz1 = v1
        kv1 = _ball_accel(z1, v1, sn[1, q], ddq, kq, mq, mgq, cq, fq)
        z2 = z0 + hh * kz1
        v2 = v0 + hh * kv1
        kz2 = v2
        kv2 = _ball_accel(z2, v2, sn[2, q], ddq, kq, mq, mgq, cq, fq)
        z3 = z0 + h * kz2
        v3 = v0 + h * kv2
        kz3 = v3
        kv3 = _ball_accel(z3, v3, sn[3, q], ddq, kq, mq, mgq, cq, fq)
        nz = z0 + h6 * (kz0 + 2 * kz1 + 2 * kz2 + kz3)
        nv = v0 + h6 * (kv0 + 2 * kv1 + 2 * kv2 + kv3)
        below = nz < zs[q]
        nz = zs[q] if below else nz
        nv = 0.0 if below else nv
        a = alive[q]
        z[q] = nz if a else z0
        v[q] = nv if a else v0


@_jit()
def _measure(j, z, v, th, om, noff, d0j, res_q, s_lo, s_hi, y, sj, lj, fin):
    """Ball j's measured gap (quantised when res_q ≠ 0), the first struck / out-of-range ball so far, and whether
    the state so far is finite (ball 0 starts each: the servo's angle and speed, then its own state)."""
    head = j == 0
    for q in range(z.size):
        zq = z[q]
        gap = d0j - zq
        yy = gap - noff[q]
        yy = np.rint(yy / res_q) * res_q if res_q != 0 else yy
        y[q] = yy
        s0 = -1 if head else sj[q]
        l0 = -1 if head else lj[q]
        f0 = (math.isfinite(th[q]) and math.isfinite(om[q])) if head else fin[q]
        fin[q] = f0 and math.isfinite(zq) and math.isfinite(v[q])
        sj[q] = j if (s0 < 0 and gap <= 0) else s0
        lj[q] = j if (l0 < 0 and (yy < s_lo or yy > s_hi)) else l0


@_jit()
def _fail_checks(al, fin, sj, lj, fcode, fball, fail_t, t):
    """Diverged (no longer finite) first, then struck a yoke / left the sensor range: the failure code, ball and
    time of each trial that fails now, and alive ← False (selects: one SIMD loop)."""
    for q in range(al.size):
        a = al[q]
        div = a and not fin[q]
        hit = a and (not div) and (sj[q] >= 0 or lj[q] >= 0)
        fcode[q] = DIVERGED if div else ((STRUCK if sj[q] >= 0 else LOST) if hit else fcode[q])
        fball[q] = (sj[q] if sj[q] >= 0 else lj[q]) if hit else fball[q]
        fail_t[q] = t if (div or hit) else fail_t[q]
        al[q] = a and not (div or hit)


@_jit()
def _trip_checks(al, ctrip, fcode, fail_t, t):
    """A live trial whose controller tripped now fails (code and time); returns whether any trial is still alive."""
    any_alive = False
    for q in range(al.size):
        a = al[q]
        trip = a and ctrip[q] != 0
        fcode[q] = TRIPPED if trip else fcode[q]
        fail_t[q] = t if trip else fail_t[q]
        a = a and not trip
        al[q] = a
        any_alive = any_alive or a
    return any_alive


@_jit()
def _command(om, thr, new_ref, alive, kick, wmax, on_error):
    """The derivative kick of a new sample (inside the speed limit at once), then θ_ref ← the command."""
    if on_error:
        for q in range(om.size):
            af = 1.0 if alive[q] else 0.0
            w = om[q] + kick * (new_ref[q] - thr[q]) * af
            om[q] = -wmax if w < -wmax else (wmax if w > wmax else w)
    for q in range(om.size):
        thr[q] = new_ref[q] if alive[q] else thr[q]


@_jit()
def _nmax(a, b):
    """np.maximum: NaN if either is NaN."""
    return a + b if (a != a or b != b) else (a if a >= b else b)


@_jit()
def _nmin(a, b):
    """np.minimum: NaN if either is NaN."""
    return a + b if (a != a or b != b) else (a if a <= b else b)


@_jit()
def _servo_stats(t, T, th, om, thr, alive, sat, fspd, fang, fcmd, maxexc, maxw, wthr, th_lo, th_hi, cmd_lo, cmd_hi,
                 theta0):
    """Time at a limit, the first time at each limit, the largest angle excursion and speed (numpy loop: masks
    multiplied by alive, np.maximum's NaN rule)."""
    for q in range(th.size):
        a = alive[q]
        af = 1.0 if a else 0.0
        w = om[q]
        at_angle = th[q] <= th_lo or th[q] >= th_hi
        fast = abs(w) >= wthr
        sat[q] = sat[q] + (T if ((fast or at_angle) and a) else 0.0)
        fspd[q] = t if (a and fast and fspd[q] != fspd[q]) else fspd[q]
        fang[q] = t if (a and at_angle and fang[q] != fang[q]) else fang[q]
        fcmd[q] = t if (a and (thr[q] <= cmd_lo or thr[q] >= cmd_hi) and fcmd[q] != fcmd[q]) else fcmd[q]
        maxexc[q] = _nmax(maxexc[q], abs(th[q] - theta0) * af)
        maxw[q] = _nmax(maxw[q], abs(w) * af)


@_jit()
def _abs_into(x, out):
    for q in range(x.size):
        out[q] = abs(x[q])


@_jit()
def _absmax_into(x, out):
    for q in range(x.size):
        out[q] = _nmax(out[q], abs(x[q]))


@_jit()
def _max_alive(acc, x, alive):
    for q in range(x.size):
        acc[q] = _nmax(acc[q], x[q] * (1.0 if alive[q] else 0.0))


@_jit()
def _max_into(acc, x):
    for q in range(x.size):
        acc[q] = _nmax(acc[q], x[q])


@_jit()
def _tail_ball(z, tsum, tlo, thi):
    for q in range(z.size):
        tsum[q] += z[q]
        tlo[q] = _nmin(tlo[q], z[q])
        thi[q] = _nmax(thi[q], z[q])


@_jit()
def _tail_command(thr, tr, tr2, trlo, trhi):
    for q in range(thr.size):
        tr[q] += thr[q]
        tr2[q] += thr[q] * thr[q]
        trlo[q] = _nmin(trlo[q], thr[q])
        trhi[q] = _nmax(trhi[q], thr[q])


@_jit(parallel=True)
def _advance(i0, i1, first0, nblocks, fp, ip, d0, m, mg, k, ddd0, c, off, kp, kd, tau, ki,
             st_ptr, st_kind, st_ball, st_value, st_trial, bs, ts, alive, fcode, fball, csat, ctrip,
             rec_z, rec_tr, rec_th):
    """Samples i0 … i1−1 of every trial; every array is ball-major (N, M) or per trial (M,)."""
    T = fp[0]
    h = fp[1]
    J = fp[3]
    kp3 = fp[4]
    kd3 = fp[5]
    wmax = fp[6]
    tmax = fp[7]
    th_lo = fp[8]
    th_hi = fp[9]
    res_q = fp[10]
    s_lo = fp[11]
    s_hi = fp[12]
    theta0 = fp[13]
    cmd_lo = fp[14]
    cmd_hi = fp[15]
    gap_lo = fp[16]
    gap_hi = fp[17]
    tau_r = fp[18]
    substeps = ip[0]
    on_error = ip[1]
    tail_from = ip[2]
    trip_n = ip[3]
    delay = ip[4]
    record = ip[5]
    integral = ip[6] != 0
    N = m.shape[0]
    M = m.shape[1]
    hh = 0.5 * h
    h6 = h / 6
    kick = kd3 / J
    wthr = wmax * (1 - 1e-9)
    z = bs[Z]
    v = bs[V]
    th = ts[TH]
    om = ts[OM]
    th_ref = ts[THREF]
    f_ext = bs[FEXT]
    for b in prange(nblocks):
        b0 = b * M // nblocks
        b1 = (b + 1) * M // nblocks
        nb = b1 - b0
        y = np.empty((N, nb))
        sn = np.empty((4, nb))
        new_ref = np.empty(nb)
        acc = np.empty((4, nb))
        fin = np.empty(nb, np.bool_)
        sj = np.empty(nb, np.int64)
        lj = np.empty(nb, np.int64)
        tmp = np.empty(nb)
        al = alive[b0:b1]
        thb = th[b0:b1]
        omb = om[b0:b1]
        thrb = th_ref[b0:b1]
        offb = off[b0:b1]
        for i in range(i0, i1):
            t = i * T
            for s in range(st_ptr[i], st_ptr[i + 1]):         # the disturbances that start at this sample
                tr = st_trial[s]
                r_lo, r_hi = (b0, b1) if tr < 0 else (max(tr, b0), min(tr + 1, b1))
                j = st_ball[s]
                for r in range(r_lo, r_hi):
                    if st_kind[s] == 0:
                        bs[REF, j, r] += st_value[s]
                    elif st_kind[s] == 1:
                        bs[NOFF, j, r] += st_value[s]
                    elif st_kind[s] == 2:
                        f_ext[j, r] += st_value[s]
                    else:
                        v[j, r] += st_value[s] / m[j, r]
            # diverged (the state is no longer finite), struck a yoke, left the sensor range
            for j in range(N):
                _measure(j, z[j, b0:b1], v[j, b0:b1], thb, omb, bs[NOFF, j, b0:b1], d0[j], res_q, s_lo, s_hi, y[j], sj,
                         lj, fin)
            _fail_checks(al, fin, sj, lj, fcode[b0:b1], fball[b0:b1], ts[FAILT, b0:b1], t)
            _law(y, bs[REF, :, b0:b1], d0, kp[:, b0:b1], kd[:, b0:b1], tau[b0:b1], T, theta0, cmd_lo, cmd_hi, gap_lo,
                 gap_hi, trip_n, delay, first0 and i == i0, bs[ZPREV, :, b0:b1], bs[VF, :, b0:b1], ts[PEND, b0:b1],
                 csat[b0:b1], ctrip[b0:b1], tau_r, bs[RF, :, b0:b1], ki[:, b0:b1], integral, ts[QINT, b0:b1], new_ref,
                 acc)
            any_alive = _trip_checks(al, ctrip[b0:b1], fcode[b0:b1], ts[FAILT, b0:b1], t)
            _command(omb, thrb, new_ref, al, kick, wmax, on_error)
            for _ in range(substeps):
                _servo_rk4(thb, omb, thrb, offb, sn, al, any_alive, hh, h, h6, kp3, kd3, tmax, J, wmax, th_lo, th_hi)
                if any_alive:                                  # RK4, as the numpy loop's
                    for j in range(N):
                        _ball_rk4(z[j, b0:b1], v[j, b0:b1], sn, ddd0[j, b0:b1], k[j, b0:b1], m[j, b0:b1],
                                  mg[j, b0:b1], c[j, b0:b1], f_ext[j, b0:b1], al, hh, h, h6, bs[ZSTOP, j, b0:b1])
            # statistics (numpy loop: masks multiplied by alive, np.maximum's NaN rule)
            _servo_stats(t, T, thb, omb, thrb, al, ts[SAT, b0:b1], ts[FSPD, b0:b1], ts[FANG, b0:b1],
                         ts[FCMD, b0:b1], ts[MAXEXC, b0:b1], ts[MAXW, b0:b1], wthr, th_lo, th_hi, cmd_lo, cmd_hi,
                         theta0)
            _abs_into(z[0, b0:b1], tmp)
            for j in range(1, N):
                _absmax_into(z[j, b0:b1], tmp)
            _max_alive(ts[MAXZ, b0:b1], tmp, al)
            if i >= tail_from:
                _abs_into(v[0, b0:b1], tmp)
                for j in range(1, N):
                    _absmax_into(v[j, b0:b1], tmp)
                _max_into(ts[TAILV, b0:b1], tmp)
                for j in range(N):
                    _tail_ball(z[j, b0:b1], bs[TSUM, j, b0:b1], bs[TLO, j, b0:b1], bs[THI, j, b0:b1])
                _tail_command(thrb, ts[TTR, b0:b1], ts[TTR2, b0:b1], ts[TTRLO, b0:b1], ts[TTRHI, b0:b1])
            if record and b0 == 0 and nb > 0:       # trial 0, read through this block's views: numba's parfor
                for j in range(N):                 # hoisting would take th[0] for loop-invariant and read it
                    rec_z[i, j] = z[j, b0]         # once per call
                rec_tr[i] = thrb[0]
                rec_th[i] = thb[0]


_key_cache_on(_advance, Path(__file__), Path(__file__).parents[1] / "rigside" / "controllaw.py",
              Path(__file__).with_name("sine.py"))


def kernel_ready() -> bool:
    """Whether the kernel runs without compiling: compiled in this process, or found in the disk cache."""
    if _advance.signatures:
        return True
    cache_file = getattr(getattr(_advance, "_cache", None), "_cache_file", None)
    if cache_file is None:
        return False                   # no cache: every process compiles
    try:
        return bool(cache_file._load_index())
    except Exception:                  # another numba's internals: assume it is there
        return True


def available_threads() -> int:
    """The threads the kernel spreads the trials over (``numba.get_num_threads()``)."""
    return numba.get_num_threads()


def _first_sample(time_s: float, n_samples: int, T: float) -> int:
    """The first sample i of the numpy loop at which ``time_s <= i*T + 1e-12`` (n_samples: never)."""
    if math.isnan(time_s) or time_s == math.inf:
        return n_samples
    i = 0 if time_s == -math.inf else max(0, min(n_samples, math.ceil(time_s / T)))
    while i > 0 and time_s <= (i - 1) * T + 1e-12:
        i -= 1
    while i < n_samples and not time_s <= i * T + 1e-12:
        i += 1
    return i


def _step_schedule(pending, n_samples: int, T: float):
    """(st_ptr, kind, ball, value, trial) of the sorted steps: step s starts at the samples st_ptr[i]…st_ptr[i+1].

    As the numpy loop applies them: in order, each at the first sample that satisfies its test and
    not before the step ahead of it.
    """
    when: list[int] = []
    for s in pending:
        i = max(when[-1] if when else 0, _first_sample(s.time_s, n_samples, T))
        if i >= n_samples:
            break                      # never reached (and neither is any later step)
        when.append(i)
    used = pending[:len(when)]
    counts = np.bincount(np.asarray(when, np.int64), minlength=n_samples)
    st_ptr = np.zeros(n_samples + 1, np.int64)
    np.cumsum(counts, out=st_ptr[1:])
    return (st_ptr, np.array([KIND_CODE[s.kind] if s.kind in KIND_CODE else 3 for s in used], np.int64),
            np.array([s.ball for s in used], np.int64), np.array([float(s.value) for s in used], float),
            np.array([-1 if s.trial is None else int(s.trial) for s in used], np.int64))


def run_compiled(ctl, pending, *, n_samples, T, h, substeps, g, J, kp3, kd3, on_error, wmax, tmax, th_lo, th_hi,
                 res_q, s_lo, s_hi, d0, m, k, dd, c, off, tail_from, record, progress, every, ball_names,
                 state: dict, failure: list, fail_t: np.ndarray, diverged_text: str) -> int:
    """Advance every trial through every sample (the numpy loop of simulate, compiled); returns tail_n.

    ``ctl`` is the run's :class:`~tuner.rigside.controller.RigController` (its state is advanced as if it had
    been stepped); ``pending`` the sorted steps; ``state`` the loop's arrays by their names in
    simulate(), updated in place; ``failure`` and ``fail_t`` are filled as the numpy loop fills them.
    """
    DIVERGED_TEXT = diverged_text
    cfg = ctl.config
    M, N = m.shape
    s = state
    f64 = np.float64

    def ball_major(a):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, f64), (M, N)).T)

    bs = np.empty((12, N, M))
    for row, name in BALL_ROWS:
        bs[row] = s[name].T
    bs[ZPREV] = ctl._z_prev
    bs[VF] = ctl._v
    bs[RF] = ctl._r_f
    ts = np.empty((18, M))
    for row, name in TRIAL_ROWS:
        ts[row] = s[name]
    ts[FAILT] = fail_t
    ts[PEND] = ctl._pending
    ts[QINT] = ctl._q_int
    alive = s["alive"].copy()
    fcode = np.zeros(M, np.int64)
    fball = np.zeros(M, np.int64)
    csat = np.ascontiguousarray(ctl._saturated, np.int64)
    ctrip = np.ascontiguousarray(ctl._trip_code, np.int64)
    window = cfg.trip_gap_window_m if cfg.trip_gap_window_m is not None else (-np.inf, np.inf)
    fp = np.array([T, h, g, J, kp3, kd3, wmax, tmax, th_lo, th_hi, res_q, s_lo, s_hi, cfg.theta0_rad,
                   cfg.angle_limits_rad[0], cfg.angle_limits_rad[1], window[0], window[1], cfg.reference_filter_s],
                  f64)
    ip = np.array([substeps, bool(on_error), tail_from,
                   -1 if cfg.trip_saturated_samples is None else cfg.trip_saturated_samples,
                   cfg.computation_delay_samples, bool(record), bool(ctl._integral)], np.int64)
    sched = _step_schedule(pending, n_samples, T)
    rec_z = s["rec_z"] if record else np.empty((0, N))
    rec_tr = s["rec_tr"] if record else np.empty(0)
    rec_th = s["rec_th"] if record else np.empty(0)
    # one block per thread: each block pays the law's array set-up every sample, and every trial of a
    # block costs the same (a failed trial is computed, not used), so more blocks would only add cost
    nblocks = max(1, min(M, numba.get_num_threads()))
    args = (nblocks, fp, ip, np.ascontiguousarray(d0.ravel(), f64), ball_major(m), ball_major(m * g), ball_major(k),
            ball_major(dd + d0), ball_major(c),
            np.ascontiguousarray(np.broadcast_to(np.asarray(off, f64), (M,))), np.ascontiguousarray(ctl._kp, f64),
            np.ascontiguousarray(ctl._kd, f64), np.ascontiguousarray(ctl._tau, f64),
            np.ascontiguousarray(ctl._ki, f64), *sched, bs, ts, alive, fcode, fball, csat, ctrip, rec_z, rec_tr, rec_th)
    # chunk ends: after every sample at which the numpy loop reports progress; without progress every
    # CHUNK samples, fewer for many trials (Ctrl-C is seen between chunks; each chunk ends in a barrier of the
    # threads, which a busy machine makes expensive, so a chunk of few trials stays CHUNK long)
    ends = _chunk_ends(n_samples, M)
    if progress is not None:
        ends |= {i + 1 for i in range(0, n_samples, every)}
    ends_sorted = sorted(ends)
    first = bool(ctl._first)
    start = 0
    with numba.parallel_chunksize(1):
        for end in ends_sorted:
            compiled_before = len(_advance.signatures)
            t0 = time.perf_counter()
            _advance(start, end, first, *args)
            if len(_advance.signatures) > compiled_before:
                _COMPILE_SECONDS.append(time.perf_counter() - t0)
            first = False
            if progress is not None and ((end - 1) % every == 0 or end == n_samples):
                progress(end / n_samples)
            start = end
    # write back: the loop's arrays, the failures, the controller's state
    for row, name in BALL_ROWS:
        s[name][...] = bs[row].T
    for row, name in TRIAL_ROWS:
        s[name][...] = ts[row]
    s["alive"][...] = alive
    fail_t[...] = ts[FAILT]
    for idx in np.flatnonzero(fcode):
        code = fcode[idx]
        failure[idx] = (f"struck yoke: {ball_names[fball[idx]]}" if code == STRUCK else
                        f"lost: {ball_names[fball[idx]]} left the sensor range" if code == LOST else
                        f"tripped: {trip_reason(int(ctrip[idx]), cfg.trip_saturated_samples)}" if code == TRIPPED
                        else DIVERGED_TEXT)
    ctl._z_prev[...] = bs[ZPREV]
    ctl._v[...] = bs[VF]
    ctl._r_f[...] = bs[RF]
    ctl._pending = ts[PEND].copy()
    ctl._q_int[...] = ts[QINT]
    ctl._saturated[...] = csat
    ctl._trip_code[...] = ctrip
    if n_samples:
        ctl._first = False
    ctl.sync_trips()
    return max(0, n_samples - tail_from)


def compile_seconds() -> list:
    """Wall time of each call of this process that compiled or loaded the kernel from the cache [s]."""
    return list(_COMPILE_SECONDS)
