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
* a trial that failed is frozen, as in the numpy loop, and costs only its bookkeeping.

The loop runs in chunks of samples, so ``progress`` is called at the same samples as the numpy
loop's and Ctrl-C is seen between chunks. Compiled code is cached on disk (``cache=True``, in
``__pycache__`` beside this file, else numba's user-wide cache dir; with no writable place numba
compiles in memory each process). numba keys its cache on this file's source only; the law lives
in ``controllaw.py``, so the key here also hashes that file (:func:`_key_cache_on`).
"""
from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

from ..rigside.controllaw import pd_law, trip_reason

__all__ = ["run_compiled", "compile_seconds", "available_threads", "kernel_ready"]

# failure codes of the kernel (turned into SimResult.failure's strings by run_compiled)
OK, STRUCK, LOST, TRIPPED, DIVERGED = 0, 1, 2, 3, 4

# rows of the packed state, ball-major: per ball and trial (bs, (rows, N, M)), per trial (ts, (rows, M))
Z, V, REF, NOFF, FEXT, TSUM, TLO, THI, ZPREV, VF, RF = range(11)
TH, OM, THREF, FAILT, MAXEXC, MAXW, SAT, MAXZ, TAILV, FSPD, FANG, FCMD, TTR, TTR2, TTRLO, TTRHI, PEND = range(17)
BALL_ROWS = ((Z, "z"), (V, "v"), (REF, "ref"), (NOFF, "n_off"), (FEXT, "f_ext"), (TSUM, "tail_sum"),
             (TLO, "tail_lo"), (THI, "tail_hi"))
TRIAL_ROWS = ((TH, "th"), (OM, "om"), (THREF, "th_ref"), (MAXEXC, "max_exc"), (MAXW, "max_w"), (SAT, "sat"),
              (MAXZ, "max_z"), (TAILV, "tail_v"), (FSPD, "first_speed"), (FANG, "first_angle"), (FCMD, "first_cmd"),
              (TTR, "tail_tr"), (TTR2, "tail_tr2"), (TTRLO, "tail_tr_lo"), (TTRHI, "tail_tr_hi"))
# disturbance kinds
KIND_CODE = {"reference": 0, "sensor": 1, "force": 2, "impulse": 3}

_COMPILE_SECONDS: list[float] = []
#: samples per kernel call when no progress is reported (0.2 s of rig time at 0.1 ms)
CHUNK = 2000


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


_law = _jit()(pd_law)


@_jit()
def _nmax(a, b):
    """np.maximum: NaN if either is NaN."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@_jit()
def _nmin(a, b):
    """np.minimum: NaN if either is NaN."""
    if a != a or b != b:
        return a + b
    return a if a <= b else b


@_jit()
def _stage(b0, nb, coef, z, v, th, om, zs, vs, ths, oms, kz, kv, kth, kom, sn, th_ref, off, ddd0, k, m, mg, c,
           f_ext, kp3, kd3, tmax, J):
    """One RK4 stage of a block (the numpy loop's deriv, the same operations in the same order).

    Input zs, vs (N, nb) and ths, oms (nb,); slopes out in kz, kv (N, nb), kth, kom (nb,); then
    (coef ≠ 0) the next stage's input, state + coef · slope, over the input. Trial q of the block
    is trial b0 + q of the run. Every trial is computed (a failed one's result is not used), as in
    the numpy loop, so the loops over trials have no branch.
    """
    for q in range(nb):
        sn[q] = math.sin(ths[q] + off[b0 + q])
    for q in range(nb):
        tq = kp3 * (th_ref[b0 + q] - ths[q]) - kd3 * oms[q]
        if tq < -tmax:
            tq = -tmax
        elif tq > tmax:
            tq = tmax
        kth[q] = oms[q]
        kom[q] = tq / J
        if coef != 0:
            ths[q] = th[b0 + q] + coef * kth[q]
            oms[q] = om[b0 + q] + coef * kom[q]
    for j in range(zs.shape[0]):
        for q in range(nb):
            r = b0 + q
            s2 = sn[q] * sn[q]
            gap = ddd0[j, r] - zs[j, q]
            lift = k[j, r] * s2 / (gap * gap)
            a = (lift - mg[j, r] - c[j, r] * vs[j, q] + f_ext[j, r]) / m[j, r]
            kv[j, q] = a
            kz[j, q] = vs[j, q]
            if coef != 0:
                zs[j, q] = z[j, r] + coef * kz[j, q]
                vs[j, q] = v[j, r] + coef * a


@_jit()
def _state_input(b0, nb, z, v, th, om, zs, vs, ths, oms):
    """The first stage's input: the block's state."""
    for j in range(zs.shape[0]):
        for q in range(nb):
            zs[j, q] = z[j, b0 + q]
            vs[j, q] = v[j, b0 + q]
    for q in range(nb):
        ths[q] = th[b0 + q]
        oms[q] = om[b0 + q]


@_jit(parallel=True)
def _advance(i0, i1, first0, nblocks, fp, ip, d0, m, mg, k, ddd0, c, off, kp, kd, tau,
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
        zs = np.empty((N, nb))
        vs = np.empty((N, nb))
        ths = np.empty(nb)
        oms = np.empty(nb)
        sn = np.empty(nb)
        kz = np.empty((4, N, nb))
        kv = np.empty((4, N, nb))
        kth = np.empty((4, nb))
        kom = np.empty((4, nb))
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
            any_alive = False
            for r in range(b0, b1):
                if alive[r]:                                   # diverged: the state is no longer finite
                    fin = math.isfinite(th[r]) and math.isfinite(om[r])
                    for j in range(N):
                        fin = fin and math.isfinite(z[j, r]) and math.isfinite(v[j, r])
                    if not fin:
                        fcode[r] = DIVERGED
                        ts[FAILT, r] = t
                        alive[r] = False
                struck_j = -1
                lost_j = -1
                for j in range(N):
                    gap = d0[j] - z[j, r]
                    yy = gap - bs[NOFF, j, r]
                    if res_q != 0:
                        yy = np.rint(yy / res_q) * res_q
                    y[j, r - b0] = yy
                    if struck_j < 0 and gap <= 0:
                        struck_j = j
                    if lost_j < 0 and (yy < s_lo or yy > s_hi):
                        lost_j = j
                if alive[r] and (struck_j >= 0 or lost_j >= 0):
                    fcode[r] = STRUCK if struck_j >= 0 else LOST
                    fball[r] = struck_j if struck_j >= 0 else lost_j
                    ts[FAILT, r] = t
                    alive[r] = False
            new_ref = _law(y, bs[REF, :, b0:b1], d0, kp[:, b0:b1], kd[:, b0:b1], tau[b0:b1], T, theta0, cmd_lo,
                           cmd_hi, gap_lo, gap_hi, trip_n, delay, first0 and i == i0, bs[ZPREV, :, b0:b1],
                           bs[VF, :, b0:b1], ts[PEND, b0:b1], csat[b0:b1], ctrip[b0:b1], tau_r, bs[RF, :, b0:b1])
            for r in range(b0, b1):
                if alive[r] and ctrip[r] != 0:
                    fcode[r] = TRIPPED
                    ts[FAILT, r] = t
                    alive[r] = False
                af = 1.0 if alive[r] else 0.0
                if on_error:                                   # the derivative kick of a new sample,
                    w = om[r] + kick * (new_ref[r - b0] - th_ref[r]) * af    # inside the speed limit at once
                    om[r] = -wmax if w < -wmax else (wmax if w > wmax else w)
                if alive[r]:
                    th_ref[r] = new_ref[r - b0]
                    any_alive = True
            for _ in range(substeps):
                if any_alive:                                  # RK4, as the numpy loop's
                    _state_input(b0, nb, z, v, th, om, zs, vs, ths, oms)
                    for st in range(4):
                        _stage(b0, nb, hh if st < 2 else (h if st == 2 else 0.0), z, v, th, om, zs, vs, ths, oms,
                               kz[st], kv[st], kth[st], kom[st], sn, th_ref, off, ddd0, k, m, mg, c, f_ext, kp3,
                               kd3, tmax, J)
                    for j in range(N):
                        for q in range(nb):
                            if alive[b0 + q]:
                                z[j, b0 + q] = z[j, b0 + q] + h6 * (kz[0, j, q] + 2 * kz[1, j, q] + 2 * kz[2, j, q]
                                                                    + kz[3, j, q])
                                v[j, b0 + q] = v[j, b0 + q] + h6 * (kv[0, j, q] + 2 * kv[1, j, q] + 2 * kv[2, j, q]
                                                                    + kv[3, j, q])
                for r in range(b0, b1):                        # the limits apply to every trial, as there
                    q = r - b0
                    a = th[r]
                    w = om[r]
                    if any_alive and alive[r]:
                        a = a + h6 * (kth[0, q] + 2 * kth[1, q] + 2 * kth[2, q] + kth[3, q])
                        w = w + h6 * (kom[0, q] + 2 * kom[1, q] + 2 * kom[2, q] + kom[3, q])
                    if w < -wmax:
                        w = -wmax
                    elif w > wmax:
                        w = wmax
                    if a < th_lo:
                        a = th_lo
                        w = 0.0
                    elif a > th_hi:
                        a = th_hi
                        w = 0.0
                    th[r] = a
                    om[r] = w
            for r in range(b0, b1):
                # statistics (numpy loop: masks multiplied by alive, np.maximum's NaN rule)
                a = alive[r]
                af = 1.0 if a else 0.0
                w = om[r]
                at_angle = th[r] <= th_lo or th[r] >= th_hi
                if (abs(w) >= wthr or at_angle) and a:
                    ts[SAT, r] = ts[SAT, r] + T
                else:
                    ts[SAT, r] = ts[SAT, r] + 0.0
                if a and abs(w) >= wthr and math.isnan(ts[FSPD, r]):
                    ts[FSPD, r] = t
                if a and at_angle and math.isnan(ts[FANG, r]):
                    ts[FANG, r] = t
                if a and (th_ref[r] <= cmd_lo or th_ref[r] >= cmd_hi) and math.isnan(ts[FCMD, r]):
                    ts[FCMD, r] = t
                ts[MAXEXC, r] = _nmax(ts[MAXEXC, r], abs(th[r] - theta0) * af)
                ts[MAXW, r] = _nmax(ts[MAXW, r], abs(w) * af)
                mz = abs(z[0, r])
                for j in range(1, N):
                    mz = _nmax(mz, abs(z[j, r]))
                ts[MAXZ, r] = _nmax(ts[MAXZ, r], mz * af)
                if i >= tail_from:
                    mv = abs(v[0, r])
                    for j in range(1, N):
                        mv = _nmax(mv, abs(v[j, r]))
                    ts[TAILV, r] = _nmax(ts[TAILV, r], mv)
                    for j in range(N):
                        bs[TSUM, j, r] += z[j, r]
                        bs[TLO, j, r] = _nmin(bs[TLO, j, r], z[j, r])
                        bs[THI, j, r] = _nmax(bs[THI, j, r], z[j, r])
                    ts[TTR, r] += th_ref[r]
                    ts[TTR2, r] += th_ref[r] * th_ref[r]
                    ts[TTRLO, r] = _nmin(ts[TTRLO, r], th_ref[r])
                    ts[TTRHI, r] = _nmax(ts[TTRHI, r], th_ref[r])
                if record and r == 0:
                    for j in range(N):
                        rec_z[i, j] = z[j, 0]
                    rec_tr[i] = th_ref[0]
                    rec_th[i] = th[0]


_key_cache_on(_advance, Path(__file__), Path(__file__).parents[1] / "rigside" / "controllaw.py")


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
    when = []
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

    bs = np.empty((11, N, M))
    for row, name in BALL_ROWS:
        bs[row] = s[name].T
    bs[ZPREV] = ctl._z_prev
    bs[VF] = ctl._v
    bs[RF] = ctl._r_f
    ts = np.empty((17, M))
    for row, name in TRIAL_ROWS:
        ts[row] = s[name]
    ts[FAILT] = fail_t
    ts[PEND] = ctl._pending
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
                   cfg.computation_delay_samples, bool(record)], np.int64)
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
            np.ascontiguousarray(ctl._kd, f64), np.ascontiguousarray(ctl._tau, f64), *sched, bs, ts, alive, fcode,
            fball, csat, ctrip, rec_z, rec_tr, rec_th)
    # chunk ends: after every sample at which the numpy loop reports progress; without progress every
    # CHUNK samples (Ctrl-C is seen between chunks; each chunk ends in a barrier of the threads, which a
    # busy machine makes expensive)
    ends = set(range(CHUNK, n_samples, CHUNK)) | {n_samples}
    if progress is not None:
        ends |= {i + 1 for i in range(0, n_samples, every)}
    ends = sorted(ends)
    first = bool(ctl._first)
    start = 0
    with numba.parallel_chunksize(1):
        for end in ends:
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
    ctl._saturated[...] = csat
    ctl._trip_code[...] = ctrip
    if n_samples:
        ctl._first = False
    ctl.sync_trips()
    return max(0, n_samples - tail_from)


def compile_seconds() -> list:
    """Wall time of each call of this process that compiled or loaded the kernel from the cache [s]."""
    return list(_COMPILE_SECONDS)
