"""The exported law as freestanding C99: a header of constants and a source of init, step and the boot check.

:func:`generate_c` turns the content of a ``tuner-controller`` file (format 1.0 to 1.3, already checked by
:func:`tuner.export.read_controller`) into two files, ``tuner_law.h`` and ``tuner_law.c``, that compute the same
commands as :class:`~tuner.rigside.controller.RigController` bit for bit: the C mirrors
:func:`~tuner.rigside.controllaw.pd_law` operation by operation (the same additions, products, quotients and
clipping, in the same order; a C ``double`` is numpy's float64), and every constant is written as a C99
hexadecimal floating constant, which is the exact double (a decimal literal may be rounded by the compiler).
The equality holds where ``double`` arithmetic is IEEE-754 binary64 without excess precision
(``FLT_EVAL_METHOD == 0``: SSE2, a double-precision FPU; the source refuses to compile otherwise) and without
fused multiply-adds (``-ffp-contract=off``; C99's ``#pragma STDC FP_CONTRACT OFF`` where the compiler honours
it). Both structures are generated: ``pd`` and ``pid`` (the integrator with conditional integration).

The C is freestanding: ``<stdint.h>`` and ``<float.h>`` only, no allocation, no libm, no global state (the
caller owns a ``tuner_law_state``); the constants are a ``static const`` parameter block.

**The boot check.** :func:`parameter_words` lists the parameter block, every constant the law uses in a fixed
order, as 64-bit words (a double as its IEEE-754 bits, an integer as int64 two's complement); the header
carries their 64-bit FNV-1a hash (:func:`fnv1a64`: offset basis 0xcbf29ce484222325, prime 0x100000001b3, over
the eight bytes of each word, least significant first), and ``tuner_law_boot_check()`` recomputes it over the
block compiled into ``tuner_law.c`` (read through a volatile pointer, so the copy in memory is what is hashed).
It fails when a constant of the header was edited, when the toolchain read one differently, or when the block in
memory is damaged. It is not a signature: anyone can recompute it (as the file's own SHA-256, which the header
also carries, ``TUNER_LAW_CONTROLLER_SHA256``).

:func:`ros2_parameters` writes the same parameter block as a ROS 2 parameter file
(``<node>: ros__parameters: …``), floats in Python's shortest repr (read back to the same double).

Needs the standard library and :mod:`tuner.rigside.controller` only (numpy): the rig side stays vendorable, and
the numbers come from :func:`~tuner.rigside.controller.config_from_content`, the reading of the file that
:func:`tuner.export.read_controller` uses too, so the C computes with exactly the config the reference runs.
"""
from __future__ import annotations

import json
import re
import struct
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .controller import ControllerConfig, config_from_content

__all__ = ["generate_c", "ros2_parameters", "parameter_block", "parameter_words", "fnv1a64", "params_fnv1a64",
           "CodegenRefused", "valid_ros2_node", "HEADER", "SOURCE", "STRUCTURES", "GENERATOR_VERSION",
           "DEFAULT_ROS2_NODE"]

HEADER, SOURCE = "tuner_law.h", "tuner_law.c"
#: the controller structures the generator writes (every structure the exporter supports)
STRUCTURES = ("pd", "pid")
#: bumped whenever the generated C changes for the same controller file
GENERATOR_VERSION = 1
DEFAULT_ROS2_NODE = "tuner_law"
FNV_OFFSET, FNV_PRIME = 0xCBF29CE484222325, 0x100000001B3
_MASK64 = (1 << 64) - 1
#: a ROS 2 node name, optionally with its namespace (/ns/node), or the wildcard /** of every node
_ROS2_NODE = re.compile(r"^(/\*\*|/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)$")


def valid_ros2_node(name: str) -> bool:
    """Whether ``name`` is a ROS 2 node name (optionally with its namespace), or the wildcard ``/**``."""
    return isinstance(name, str) and _ROS2_NODE.match(name) is not None


class CodegenRefused(ValueError):
    """The controller cannot be generated as C (one line: which key, why)."""


@dataclass(frozen=True)
class Constant:
    """One entry of the parameter block: ``name`` (the struct field and ROS 2 parameter, unit in it; the macro
    is ``TUNER_LAW_`` + its upper case, ``_j`` per ball), the value(s), ``kind`` "double" or "int", and what it
    is (the header's comment)."""

    name: str
    value: Any                # float, int, or a tuple of floats (one per ball)
    kind: str
    doc: str

    @property
    def per_ball(self) -> bool:
        return isinstance(self.value, tuple)


def _refuse_unsupported(cfg: ControllerConfig) -> None:
    if cfg.structure not in STRUCTURES:
        raise CodegenRefused(f"structure {cfg.structure!r} has no C generator (it writes {', '.join(STRUCTURES)})")
    if cfg.computation_delay_samples not in (0, 1):
        raise CodegenRefused(f"servo.computation_delay_samples is {cfg.computation_delay_samples!r}: the law holds "
                             "at most one pending command (0 or 1 sample)")
    if cfg.n_balls < 1:
        raise CodegenRefused("balls is empty: the law needs at least one ball")


def parameter_block(cfg: ControllerConfig) -> tuple[Constant, ...]:
    """Every constant the law uses, in the order of the boot check's hash (SI units, radians); raises
    :class:`CodegenRefused` for a law the generator does not write."""
    _refuse_unsupported(cfg)
    window = cfg.trip_gap_window_m
    trip_n = -1 if cfg.trip_saturated_samples is None else int(cfg.trip_saturated_samples)
    block = [
        Constant("n_balls", cfg.n_balls, "int", "balls, in the file's order"),
        Constant("structure_pid", int(cfg.structure == "pid"), "int", "1: the pid structure's integrator Q"),
        Constant("sample_time_s", cfg.sample_time_s, "double", "T [s], tuner_law_step runs once every T"),
        Constant("derivative_filter_s", cfg.derivative_filter_s, "double", "tau [s] of the derivative filter"),
        Constant("reference_filter_s", cfg.reference_filter_s, "double",
                 "tau_r [s] of the reference prefilter (0: none)"),
        Constant("theta0_rad", cfg.theta0_rad, "double", "theta0 [rad], the operating angle"),
        Constant("angle_min_rad", cfg.angle_limits_rad[0], "double", "lower clip of the command [rad]"),
        Constant("angle_max_rad", cfg.angle_limits_rad[1], "double", "upper clip of the command [rad]"),
        Constant("gap_trip", int(window is not None), "int", "1: a measured gap outside the window trips"),
        Constant("gap_window_min_m", 0.0 if window is None else window[0], "double",
                 "trip window, lower end [m] (gap_window_m and sensor_range_m; unused when gap_trip is 0)"),
        Constant("gap_window_max_m", 0.0 if window is None else window[1], "double",
                 "trip window, upper end [m] (unused when gap_trip is 0)"),
        Constant("trip_saturated_samples", trip_n, "int",
                 "trip after more than this many consecutive saturated samples (-1: never)"),
        Constant("computation_delay_samples", int(cfg.computation_delay_samples), "int",
                 "D [samples] (1: step returns the command computed one sample before)"),
        Constant("setpoint_gap_m", tuple(cfg.setpoint_gaps_m), "double", "setpoint gap d_j0 [m]"),
        Constant("kp_rad_per_m", tuple(cfg.kp_rad_per_m), "double", "kp_j [rad/m]"),
        Constant("kd_rad_s_per_m", tuple(cfg.kd_rad_s_per_m), "double", "kd_j [rad*s/m]"),
    ]
    if cfg.integral_gains_rad_per_m_s is not None:
        block.append(Constant("ki_rad_per_m_s", tuple(cfg.integral_gains_rad_per_m_s), "double",
                              "ki_j [rad/(m*s)], the integral gain"))
    return tuple(block)


def _word(x, kind: str) -> int:
    if kind == "int":
        return int(x) & _MASK64
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def parameter_words(cfg: ControllerConfig) -> list[int]:
    """The parameter block as the boot check hashes it: one 64-bit word a value, a per-ball constant ball 0 first."""
    out: list[int] = []
    for c in parameter_block(cfg):
        out += [_word(v, c.kind) for v in (c.value if c.per_ball else (c.value,))]
    return out


def fnv1a64(words) -> int:
    """64-bit FNV-1a over the eight bytes of each word, least significant byte first."""
    h = FNV_OFFSET
    for w in words:
        for i in range(8):
            h = ((h ^ ((w >> (8 * i)) & 0xFF)) * FNV_PRIME) & _MASK64
    return h


def params_fnv1a64(cfg: ControllerConfig) -> int:
    """The boot check's hash of the parameter block (``TUNER_LAW_PARAMS_FNV1A64``)."""
    return fnv1a64(parameter_words(cfg))


# ---------------------------------------------------------------- text helpers
def _comment(text: str) -> str:
    """Text safe on one line of a C block comment or a YAML comment: ASCII, every other character and every
    control character escaped (``\\n``, ``\\xe9``), no comment terminator."""
    return str(text).encode("unicode_escape").decode("ascii").replace("*/", "* /")


def _c_string(text: str) -> str:
    """A C string literal of ``text`` (printable ASCII kept, every other byte as a three-digit octal escape)."""
    out = []
    for b in str(text).encode("utf-8"):
        ch = chr(b)
        out.append("\\" + ch if ch in '"\\' else ch if 32 <= b < 127 and ch != "?" else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def _c_double(x: float) -> str:
    return f"({float(x).hex()})"


def _c_int(x: int) -> str:
    return f"({int(x)})" if x < 0 else str(int(x))


def _section(content: Mapping, key: str) -> Mapping:
    """``content[key]`` when it is a mapping, else an empty one."""
    x = content.get(key)
    return x if isinstance(x, Mapping) else {}


def _identity(content: Mapping) -> dict:
    """What the files say of the controller file they were generated from."""
    ck, rig = _section(content, "checksum"), _section(content, "rig")
    names = [str(b.get("name", j)) if isinstance(b, Mapping) else str(j) for j, b in enumerate(content["balls"])]
    return {"format": str(content.get("format")), "format_version": str(content.get("format_version")),
            "controller_sha256": str(ck.get("value")), "rig_name": str(rig.get("name")), "ball_names": names}


# ---------------------------------------------------------------- the header
_HEADER_PREAMBLE = """\
/* {header} -- the control law of the controller file of rig {rig}, in freestanding C99.
 *
 * Generated by tuner codegen (generator version {gen}) from the {fmt} {version} file whose checksum.value
 * (SHA-256 of its canonical content) is
 *   {sha}
 * structure {structure}. Do not edit: tuner_law_boot_check() fails when a constant below is not the file's.
 *
 * The law, per sample k and ball j (the file's difference_equations; y: measured gap, r: reference, both in m,
 * z and r up-positive; T = TUNER_LAW_SAMPLE_TIME_S, tau = TUNER_LAW_DERIVATIVE_FILTER_S,
 * tau_r = TUNER_LAW_REFERENCE_FILTER_S, D = TUNER_LAW_COMPUTATION_DELAY_SAMPLES):
{equations}
{trip_rule}
 *   The trip window is [TUNER_LAW_GAP_WINDOW_MIN_M, TUNER_LAW_GAP_WINDOW_MAX_M] = gap_window_m and
 *   sensor_range_m intersected; a trip latches (state->trip_code keeps the first reason).
{anti_windup}\
 *
 * Calling convention (docs/export-format.md, "Running the law in C"): call tuner_law_boot_check() once at
 * start-up (0: the parameter block is the file's) and tuner_law_init() once; then, every T seconds, read the
 * gaps, call tuner_law_step() and write the value it returns to the servo at once. With D = 1 that value is the
 * command computed from the previous sample's gaps (the first call returns theta0): the one-sample computation
 * delay of the file is inside the law, so the platform must not add another. reference_m may be NULL (r = 0).
 *
 * Units: SI, angles in radians, each constant's unit in its name. Values are C99 hexadecimal floating constants,
 * the exact doubles of the file (the decimal value in the comment). Bit-for-bit equality with the reference
 * implementation (tuner.rigside.controller.RigController) needs IEEE-754 doubles with FLT_EVAL_METHOD == 0 and
 * no fused multiply-add (compile with -ffp-contract=off or the equivalent).
 *
 * Boot check: TUNER_LAW_PARAMS_FNV1A64 is the 64-bit FNV-1a hash (offset basis 0xcbf29ce484222325, prime
 * 0x100000001b3) of the parameter block: the constants from TUNER_LAW_N_BALLS to the last per-ball constant, in
 * the order below (a per-ball constant ball 0 first), each as one 64-bit word (a double: its IEEE-754 bits; an
 * integer: int64 two's complement) hashed as its eight bytes, least significant first.
 */
#ifndef TUNER_LAW_H
#define TUNER_LAW_H

#include <stdint.h>

#define TUNER_LAW_FORMAT {fmt_c}
#define TUNER_LAW_FORMAT_VERSION {version_c}
#define TUNER_LAW_CONTROLLER_SHA256 {sha_c}
#define TUNER_LAW_RIG_NAME {rig_c}
#define TUNER_LAW_STRUCTURE {structure_c}
#define TUNER_LAW_GENERATOR_VERSION {gen}

/* ---------------------------------------------------------------- the parameter block (hashed in this order) */
"""

_HEADER_API = """
/* the boot check's hash of the parameter block (see the top of this file) */
#define TUNER_LAW_PARAMS_FNV1A64 UINT64_C({fnv})

/* state->trip_code */
#define TUNER_LAW_TRIP_NONE 0        /* running */
#define TUNER_LAW_TRIP_GAP_WINDOW 1  /* a measured gap left the trip window */
#define TUNER_LAW_TRIP_SATURATED 2   /* the raw command stayed at or beyond an angle limit too long */

/* The law's state: the caller owns it (one per controller; nothing of the law lives in a global). */
typedef struct tuner_law_state {{
    double z_prev_m[TUNER_LAW_N_BALLS];    /* z_j[k-1] [m] */
    double v_m_per_s[TUNER_LAW_N_BALLS];   /* v_j[k-1], the filtered derivative [m/s] */
    double rho_m[TUNER_LAW_N_BALLS];       /* rho_j[k-1], the prefiltered reference [m] */
    double q_rad;                          /* Q[k-1], the integrator [rad] (pid; stays 0 for pd) */
    double pending_rad;                    /* the command computed one sample before (D = 1) [rad] */
    int64_t saturated_samples;             /* consecutive samples with the raw command at or beyond a limit */
    int trip_code;                         /* TUNER_LAW_TRIP_*: latched, the first reason */
    int first;                             /* 1 until the first sample (z_j[-1] = z_j[0], rho_j[-1] = r_j[0]) */
}} tuner_law_state;

/* Reset the state: no trip, pending command theta0, the next sample is the first. */
void tuner_law_init(tuner_law_state *state);

/* One sample: the measured gaps [m] and the references [m, up-positive; NULL: 0] -> the angle command [rad]
 * to write now (0 rad once tripped). */
double tuner_law_step(tuner_law_state *state, const double measured_gap_m[TUNER_LAW_N_BALLS],
                      const double reference_m[TUNER_LAW_N_BALLS]);

/* The FNV-1a hash of the parameter block compiled into tuner_law.c, recomputed from memory. */
uint64_t tuner_law_params_fnv1a64(void);

/* 0 when the compiled parameter block hashes to TUNER_LAW_PARAMS_FNV1A64, -1 otherwise (do not run). */
int tuner_law_boot_check(void);

#endif /* TUNER_LAW_H */
"""


def _define(name: str, value: str, doc: str) -> str:
    return f"#define {name} {value}".ljust(62) + f" /* {_comment(doc)} */"


def _header_constants(block, names) -> list[str]:
    lines = []
    for c in block:
        fmt = _c_double if c.kind == "double" else _c_int
        if not c.per_ball:
            doc = f"{c.value!r}: {c.doc}" if c.kind == "double" else c.doc
            if c.name == "n_balls":
                doc += ": " + ", ".join(names)
            lines.append(_define(f"TUNER_LAW_{c.name.upper()}", fmt(c.value), doc))
            continue
        for j, x in enumerate(c.value):
            lines.append(_define(f"TUNER_LAW_{c.name.upper()}_{j}", fmt(x), f"{x!r}: {c.doc} of ball {j} ({names[j]})"))
    return lines


def _wrapped(text: str, first: str) -> str:
    """``text`` as comment lines of at most 110 columns, the first starting with ``first``."""
    return "\n".join(textwrap.wrap(_comment(text), 110, initial_indent=f" * {first}", subsequent_indent=" *   "))


def _header(cfg: ControllerConfig, content: Mapping, block) -> str:
    ident = _identity(content)
    eqs = [" *   " + _comment(line) for line in content.get("difference_equations") or []]
    safety, integral = _section(content, "safety"), _section(content, "integral")
    aw = _wrapped(integral["anti_windup"], "Anti-windup (the file's integral.anti_windup): ") + "\n" \
        if cfg.structure == "pid" and integral.get("anti_windup") else ""
    text = _HEADER_PREAMBLE.format(
        header=HEADER, rig=_comment(ident["rig_name"]), gen=GENERATOR_VERSION, fmt=_comment(ident["format"]),
        version=_comment(ident["format_version"]), sha=_comment(ident["controller_sha256"]),
        structure=cfg.structure, equations="\n".join(eqs) if eqs else " *   (the file states none)",
        trip_rule=_wrapped(safety.get("trip_rule", "see docs/export-format.md"), "Trip rule (the file's "
                           "safety.trip_rule): "), anti_windup=aw,
        fmt_c=_c_string(ident["format"]), version_c=_c_string(ident["format_version"]),
        sha_c=_c_string(ident["controller_sha256"]), rig_c=_c_string(ident["rig_name"]),
        structure_c=_c_string(cfg.structure))
    body = "\n".join(_header_constants(block, [_comment(n) for n in ident["ball_names"]]))
    return text + body + "\n" + _HEADER_API.format(fnv=f"0x{params_fnv1a64(cfg):016x}")


# ---------------------------------------------------------------- the source
_SOURCE_PREAMBLE = """\
/* {source} -- the control law of {header} (generated by tuner codegen; see {header} for the law, the
 * calling convention and the boot check). Each line of tuner_law_step mirrors one line of the reference,
 * tuner/rigside/controllaw.py (pd_law), in the same order: the commands are the same doubles.
 * Freestanding: <stdint.h> and <float.h> only, no allocation, no libm, no global state.
 */
#include "{header}"

#include <float.h>

#if !defined(FLT_EVAL_METHOD) || FLT_EVAL_METHOD != 0
#error "tuner_law.c needs doubles evaluated as doubles (FLT_EVAL_METHOD == 0, e.g. SSE2), or its commands differ"
#endif
#if DBL_MANT_DIG != 53 || DBL_MAX_EXP != 1024
#error "tuner_law.c needs IEEE-754 binary64 doubles"
#endif
#if defined(__clang__) || !defined(__GNUC__)
#pragma STDC FP_CONTRACT OFF
#endif

struct tuner_law_params {{
{fields}
}};

/* the parameter block: what the law computes with and what the boot check hashes */
static const struct tuner_law_params tuner_law_params = {{
{values}
}};

static uint64_t fnv1a64_word(uint64_t h, uint64_t word)
{{
    int i;
    for (i = 0; i < 8; ++i) {{
        h ^= (word >> (8 * i)) & 0xffu;
        h *= UINT64_C(0x100000001b3);
    }}
    return h;
}}

static uint64_t double_bits(double x)
{{
    union {{
        double d;
        uint64_t u;
    }} bits;
    bits.d = x;
    return bits.u;
}}

uint64_t tuner_law_params_fnv1a64(void)
{{
    const volatile struct tuner_law_params *p = &tuner_law_params;   /* volatile: hash the copy in memory */
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    int j;
{hash_lines}
    return h;
}}

int tuner_law_boot_check(void)
{{
    return tuner_law_params_fnv1a64() == TUNER_LAW_PARAMS_FNV1A64 ? 0 : -1;
}}

void tuner_law_init(tuner_law_state *state)
{{
    int j;
    for (j = 0; j < TUNER_LAW_N_BALLS; ++j) {{
        state->z_prev_m[j] = 0.0;
        state->v_m_per_s[j] = 0.0;
        state->rho_m[j] = 0.0;
    }}
    state->q_rad = 0.0;
    state->pending_rad = tuner_law_params.theta0_rad;
    state->saturated_samples = 0;
    state->trip_code = TUNER_LAW_TRIP_NONE;
    state->first = 1;
}}
"""

_STEP = """
double tuner_law_step(tuner_law_state *state, const double measured_gap_m[TUNER_LAW_N_BALLS],
                      const double reference_m[TUNER_LAW_N_BALLS])
{{
    const struct tuner_law_params *p = &tuner_law_params;
    const double T = p->sample_time_s;
    const double tau = p->derivative_filter_s;
    const double tau_r = p->reference_filter_s;
    double pe = 0.0;                        /* sum_j kp_j*(z_j - rho_j) */
    double pv = 0.0;                        /* sum_j kd_j*v_j */
{pid_decl}\
    double raw, cmd, out;
    int out_of_window = 0;
    int j;

    for (j = 0; j < TUNER_LAW_N_BALLS; ++j) {{
        const double y = measured_gap_m[j];
        const double r = reference_m != 0 ? reference_m[j] : 0.0;
        const double z = p->setpoint_gap_m[j] - y;                 /* z_j[k] = d_j0 - y_j[k] */
        double v, e;
        if (state->first) {{
            state->z_prev_m[j] = z;                                  /* z_j[-1] = z_j[0] */
        }}
        v = (tau * state->v_m_per_s[j] + (z - state->z_prev_m[j])) / (tau + T);
        state->v_m_per_s[j] = v;
        state->z_prev_m[j] = z;
        if (tau_r > 0 && !state->first) {{
            state->rho_m[j] = (tau_r * state->rho_m[j] + T * r) / (tau_r + T);
        }} else {{
            state->rho_m[j] = r;                                     /* rho_j[-1] = r_j[0]; tau_r = 0: rho = r */
        }}
        e = z - state->rho_m[j];
        if (j == 0) {{
            pe = e * p->kp_rad_per_m[0];
            pv = v * p->kd_rad_s_per_m[0];
{pid_first}\
        }} else {{
            pe = pe + e * p->kp_rad_per_m[j];
            pv = pv + v * p->kd_rad_s_per_m[j];
{pid_next}\
        }}
        if (!(y >= p->gap_window_min_m && y <= p->gap_window_max_m)) {{   /* outside, or not a number */
            out_of_window = 1;
        }}
    }}
{command}\
    cmd = raw < p->angle_min_rad ? p->angle_min_rad : (raw > p->angle_max_rad ? p->angle_max_rad : raw);
    /* the trip codes latch: the first reason stays */
    if (p->gap_trip && out_of_window && state->trip_code == TUNER_LAW_TRIP_NONE) {{
        state->trip_code = TUNER_LAW_TRIP_GAP_WINDOW;
    }}
    if (p->trip_saturated_samples >= 0) {{
        state->saturated_samples = (raw <= p->angle_min_rad || raw >= p->angle_max_rad)
                                   ? state->saturated_samples + 1 : 0;
        if (state->saturated_samples > p->trip_saturated_samples && state->trip_code == TUNER_LAW_TRIP_NONE) {{
            state->trip_code = TUNER_LAW_TRIP_SATURATED;
        }}
    }}
    if (p->computation_delay_samples) {{
        out = state->pending_rad;                                    /* theta_ref[k] = command of sample k-1 */
        state->pending_rad = cmd;
    }} else {{
        out = cmd;
    }}
    if (state->trip_code != TUNER_LAW_TRIP_NONE) {{
        out = 0.0;                                                   /* tripped: 0 rad, no delay */
        state->pending_rad = 0.0;
    }}
    state->first = 0;
    return out;
}}
"""

_PD_COMMAND = """\
    raw = p->theta0_rad + (-(pe + pv));
"""
_PID_COMMAND = """\
    {
        /* Q[k] = Q[k-1] + T*sum_j ki_j*(z_j - rho_j), held when the raw command with the update lies at or
         * beyond a limit and the update drives it further (conditional integration, the anti-windup) */
        const double step = T * pi;
        const double trial = state->q_rad + step;
        int held;
        raw = p->theta0_rad + (-(pe + pv + trial));
        held = (raw >= p->angle_max_rad && step < 0) || (raw <= p->angle_min_rad && step > 0);
        if (!held) {
            state->q_rad = trial;
        }
        raw = p->theta0_rad + (-(pe + pv + state->q_rad));
    }
"""


def _source(cfg: ControllerConfig, block) -> str:
    pid = cfg.structure == "pid"
    fields, values, hashes = [], [], []
    for c in block:
        ctype = "double" if c.kind == "double" else "int64_t"
        macro = f"TUNER_LAW_{c.name.upper()}"
        if c.per_ball:
            fields.append(f"    {ctype} {c.name}[TUNER_LAW_N_BALLS];")
            values.append("    {" + ", ".join(f"{macro}_{j}" for j in range(len(c.value))) + "},")
            word = "double_bits(p->{}[j])" if c.kind == "double" else "(uint64_t)p->{}[j]"
            hashes.append(f"    for (j = 0; j < TUNER_LAW_N_BALLS; ++j) {{\n        h = fnv1a64_word(h, "
                          f"{word.format(c.name)});\n    }}")
        else:
            fields.append(f"    {ctype} {c.name};")
            values.append(f"    {macro},")
            word = "double_bits(p->{})" if c.kind == "double" else "(uint64_t)p->{}"
            hashes.append(f"    h = fnv1a64_word(h, {word.format(c.name)});")
    text = _SOURCE_PREAMBLE.format(source=SOURCE, header=HEADER, fields="\n".join(fields),
                                   values="\n".join(values), hash_lines="\n".join(hashes))
    return text + _STEP.format(
        pid_decl="    double pi = 0.0;                        /* sum_j ki_j*(z_j - rho_j) */\n" if pid else "",
        pid_first="            pi = e * p->ki_rad_per_m_s[0];\n" if pid else "",
        pid_next="            pi = pi + e * p->ki_rad_per_m_s[j];\n" if pid else "",
        command=_PID_COMMAND if pid else _PD_COMMAND)


def generate_c(content: Mapping) -> dict[str, str]:
    """``{"tuner_law.h": text, "tuner_law.c": text}`` for a checked controller file's content.

    Raises
    ------
    CodegenRefused
        A law the generator does not write (a structure it does not know, a delay other than 0 or 1 sample).
    """
    cfg = config_from_content(dict(content))
    block = parameter_block(cfg)
    return {HEADER: _header(cfg, content, block), SOURCE: _source(cfg, block)}


# ---------------------------------------------------------------- ROS 2
def _yaml_scalar(x) -> str:
    """A YAML scalar that PyYAML and ROS 2 (rcl_yaml_param_parser) read as the same typed value: a double in
    Python's shortest repr (with ``.0`` before a bare exponent, so that it is a float in YAML 1.1 too), an
    integer, a bool, or a double-quoted string."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        text = repr(x)
        if "." not in text and "e" in text:
            text = text.replace("e", ".0e", 1)
        return text
    return json.dumps(str(x))


def _yaml_value(x) -> str:
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(v) for v in x) + "]"
    return _yaml_scalar(x)


def ros2_parameters(content: Mapping, node: str = DEFAULT_ROS2_NODE) -> str:
    """The parameter block (and what identifies the file) as a ROS 2 parameter YAML file for ``node``."""
    if not valid_ros2_node(node):
        raise CodegenRefused(f"the ROS 2 node name {node!r} is not a node name ([A-Za-z_][A-Za-z0-9_]*, "
                             "optionally /namespace/, or /**)")
    cfg = config_from_content(dict(content))
    block = parameter_block(cfg)
    ident = _identity(content)
    params: dict[str, Any] = {
        "format": ident["format"], "format_version": ident["format_version"],
        "controller_sha256": ident["controller_sha256"], "rig_name": ident["rig_name"],
        "structure": cfg.structure, "ball_names": ident["ball_names"], "generator_version": GENERATOR_VERSION,
    }
    for c in block:
        params[c.name] = [float(v) for v in c.value] if c.per_ball else \
            (float(c.value) if c.kind == "double" else int(c.value))
    params["params_fnv1a64"] = f"0x{params_fnv1a64(cfg):016x}"
    lines = [f"# ROS 2 parameters of the control law of rig {ident['rig_name']!s} (tuner codegen, generator version "
             f"{GENERATOR_VERSION})",
             f"# from the {ident['format']} {ident['format_version']} file with checksum.value "
             f"{ident['controller_sha256']}; the same values as tuner_law.h (SI units, radians, unit in each name;",
             "# floats in their shortest exact decimal form). params_fnv1a64 is the boot check's hash of the",
             "# parameter block n_balls ... the last per-ball array (docs/export-format.md).",
             f"{node}:", "  ros__parameters:"]
    lines += [f"    {k}: {_yaml_value(v)}" for k, v in params.items()]
    return "\n".join(_comment(line) if line.startswith("#") else line for line in lines) + "\n"
