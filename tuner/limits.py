"""Resource limits: inputs beyond these are refused up front (exit status 2), never run.

Each limit keeps one command within seconds to minutes and well under a gigabyte of memory;
``docs/parameter-file.md`` lists them (generated from :data:`TABLE` by ``python -m tuner.model.schema``).
"""
from __future__ import annotations

__all__ = ["seed_arg", "MAX_FILE_BYTES", "MAX_YAML_DEPTH", "MAX_YAML_ALIASES", "MAX_YAML_NODES", "MAX_INT_DIGITS",
           "MAX_GAIN", "MAX_BALLS", "MAX_SIM_SAMPLES", "MAX_TRIALS", "MAX_TRIAL_SAMPLES", "MAX_REGION_SAMPLES",
           "MAX_REGION_RESOLUTION", "MAX_STARTS", "MAX_TIME_LIMIT_S", "MAX_STUDY_POINTS", "MAX_PLANTS",
           "MAX_STARTUP_RIGS", "MAX_STARTUP_BALLS", "MAX_SURVIVE_DURATION_S", "MAX_SPEC_BOUND", "MAX_TRIAL_SECONDS",
           "TABLE", "render_markdown"]

MAX_FILE_BYTES = 1 << 20          # any YAML file the tool reads (parameter, gains, controller)
MAX_YAML_DEPTH = 64               # nesting of mappings and lists
MAX_YAML_ALIASES = 100            # uses of an anchor (*name)
MAX_YAML_NODES = 100_000          # values after expanding every alias
MAX_INT_DIGITS = 30               # digits of an integer literal (|x| < 1e30)
MAX_GAIN = 1e12                   # |kp| [rad/m] and |kd| [rad·s/m]: beyond, the polynomial overflows
MAX_BALLS = 16                    # balls of a rig
MAX_SIM_SAMPLES = 2_000_000       # controller samples of one simulated run (duration / sample time)
MAX_TRIALS = 1_000_000            # Monte Carlo trials (validate, export --trials)
MAX_TRIAL_SAMPLES = 10_000_000_000  # trials x samples of one Monte Carlo run
MAX_REGION_SAMPLES = 100_000_000  # region --samples
MAX_REGION_RESOLUTION = 2000      # region --resolution (grid points per axis of each slice)
MAX_STARTS = 10_000               # tune --starts (and tuning.starts): the start points are built up front
MAX_TIME_LIMIT_S = 86_400.0       # tune --time-limit: one day
MAX_STUDY_POINTS = 100_000        # points of one study (tuner study): the point list is built up front
MAX_PLANTS = 10_000               # rigs a design is judged on at once (survive --rigs, --vertices)
MAX_STARTUP_RIGS = 200_000        # startup --rigs (analytic: a few arrays per rig)
MAX_STARTUP_BALLS = 5             # tuner startup: the box has 2^(3N+1) vertices, each scale bisected
MAX_SURVIVE_DURATION_S = 20.0     # survive --duration: every case of every round runs that long
MAX_TRIAL_SECONDS = 5_000_000    # simulated trial-seconds of one survive or validate --spec (estimated up front)
MAX_SPEC_BOUND = 1e9              # a finite ω_max [rad/s] or S bound [m/m]: beyond, the NLP cannot tell it from none

TABLE = (
    ("any YAML file (parameter, gains, controller file)", f"at most {MAX_FILE_BYTES} bytes"),
    ("nesting of mappings and lists", f"at most {MAX_YAML_DEPTH} levels"),
    ("aliases (`*name`)", f"at most {MAX_YAML_ALIASES}; an alias inside its own anchor is refused"),
    ("values after expanding every alias", f"at most {MAX_YAML_NODES}"),
    ("an integer literal", f"at most {MAX_INT_DIGITS} digits"),
    ("duplicate keys in one mapping", "refused, naming the key and both lines"),
    ("balls", f"at most {MAX_BALLS}"),
    ("a gain (`--gains`, gains files)", f"at most {MAX_GAIN:g} in magnitude (kp in rad/m, kd in rad·s/m)"),
    ("samples of one simulated run (`simulate --duration` / sample time)", f"at most {MAX_SIM_SAMPLES}"),
    ("Monte Carlo trials (`validate --trials`, `export --trials`)", f"at most {MAX_TRIALS}"),
    ("trials × samples of one Monte Carlo run", f"at most {MAX_TRIAL_SAMPLES:.0e}"),
    ("`region --samples`", f"at most {MAX_REGION_SAMPLES:.0e}"),
    ("`region --resolution`", f"10 to {MAX_REGION_RESOLUTION}"),
    ("`tune --starts` (and `tuning.starts`)", f"1 to {MAX_STARTS}"),
    ("`tune --time-limit`", f"more than 0 s, at most {MAX_TIME_LIMIT_S:g} s"),
    ("points of one study (`tuner study`)", f"at most {MAX_STUDY_POINTS}"),
    ("rigs a design is judged on at once (`survive --rigs`, `--vertices`)", f"at most {MAX_PLANTS}"),
    ("`startup --rigs`", f"at most {MAX_STARTUP_RIGS}"),
    ("`survive --tolerance`", "at least 1e-3 (relative), below 1"),
    ("quantisation phases and RK4 steps a sample (`survive --phases`, `--fraction-phases`, `--substeps`; "
     "`validate --phases`)", "1 to 64"),
    ("`survive --fraction-per-octave`", "1 to 48; the failing fraction's runs (cases × lattice points × phases × "
     f"rigs) at most {MAX_TRIALS}"),
    ("`survive --duration`", f"more than 0 s, at most {MAX_SURVIVE_DURATION_S:g} s"),
    ("simulation of one `survive` (its envelope's trial-seconds, estimated from cases × phases × rigs × duration × "
     "RK4 steps a sample / 2) or one `validate --spec` (rigs × runs × duration)", f"at most {MAX_TRIAL_SECONDS:.0e} "
     "trial-seconds (about 20 minutes on a fast 2-core machine, hours on a slow one)"),
    ("`study --connect-timeout`", "more than 0 s, at most 3600 s"),
    ("`study --workers` (local cluster)", "0 (serial) to 1024 asked; it runs at most one worker a point to compute "
     "and one a CPU, and says so"),
    ("a bound on ω_max or S (`tuning.max_natural_frequency_rad_s`, `tuning.max_static_sensitivity`, "
     "`--max-natural-frequency`, `--max-static-sensitivity`)", f"at most {MAX_SPEC_BOUND:g} (rad/s, m/m): beyond, "
     "the NLP's scaling cannot tell it from no bound; omit it (or give `inf` on the command line) for none"),
    ("balls of a rig for `tuner startup` (its box has 2^(3N+1) vertices)", f"at most {MAX_STARTUP_BALLS}"),
)


def render_markdown() -> str:
    lines = ["## Limits", "",
             "Inputs beyond these limits are refused before anything runs (one line, exit status 2); each keeps "
             "a command within minutes and well under a gigabyte of memory (`tuner/limits.py`).", "",
             "| what | limit |", "|---|---|"]
    lines += [f"| {what} | {limit} |" for what, limit in TABLE]
    return "\n".join(lines) + "\n"


def seed_arg(text: str) -> int:
    """argparse type of every ``--seed``: a whole number in [0, 2^32) (numpy's seed range), else a one-line error."""
    import argparse
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number in [0, 2^32); got {text!r}") from None
    if not 0 <= v < 2 ** 32:
        raise argparse.ArgumentTypeError(f"must be a whole number in [0, 2^32); got {text!r}")
    return v
