"""Reference rigs shared by every test, and a hypothesis strategy for random rigs."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

import tuner
from tuner.model.rig import Ball, ControllerSpec, Magnet, Rig, Servo

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"



def pytest_sessionstart(session):
    """Compile the simulation kernel once, or load it from numba's disk cache, before any test.

    Every later simulate() (in this process, and in the CLI subprocesses, which then find it in the
    cache) runs compiled without paying the compile inside a test's time limit.
    """
    try:
        from tuner.sim import simkernel  # noqa: F401
    except ImportError:
        return
    from tuner.model.closed_loop import Gains
    from tuner.sim.simulate import controller_config, simulate
    rig = tuner.load_rig(PROBLEMS / "sun2018-decay.yaml")
    simulate(rig, controller_config(rig, Gains(kp=(-3372.39, 4125.44), kd=(-36.9985, 40.191))), duration_s=2e-4,
             record=False, engine="numba")


def pinned_mismatch() -> list[str]:
    """The numerical libraries whose installed release is not the one of constraints/pinned.txt (empty: the pinned
    set, the releases the committed results were made with)."""
    from tuner.provenance import differences_from_pins
    return differences_from_pins(ROOT / "constraints" / "pinned.txt")


def pytest_collection_modifyitems(config, items):
    """``@pytest.mark.pinned``: a test that recomputes committed numbers exactly (an optimiser's output, to the last
    digit) holds with the pinned releases only; with others it is skipped, saying which release differs."""
    miss = pinned_mismatch()
    if not miss:
        return
    skip = pytest.mark.skip(reason="recomputes committed numbers exactly, which only the releases of "
                                   "constraints/pinned.txt made: installed " + ", ".join(miss))
    for item in items:
        if "pinned" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def _run_outside_the_checkout(tmp_path_factory):
    """Every test runs with the working directory outside the checkout: a path relative to the
    repository root (``problems/…``) fails here instead of only when pytest is started elsewhere."""
    old = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    yield
    os.chdir(old)


settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci")

PUBLISHED = (-91745.97, -1326.62, 117989.58, 1601.62)


@pytest.fixture(scope="session")
def paper_rig() -> Rig:
    """The paper's rig with the decay spec of problems/sun2018-decay.yaml (most tests test that tuning)."""
    return tuner.load_rig(PROBLEMS / "sun2018-decay.yaml")


@pytest.fixture(scope="session")
def shipped_rig() -> Rig:
    """problems/sun2018.yaml itself: the rig of the committed results (its survival spec, its SHA-256)."""
    return tuner.load_rig(PROBLEMS / "sun2018.yaml")


@pytest.fixture(scope="session")
def swapped_rig() -> Rig:
    return tuner.load_rig(PROBLEMS / "sun2018-swapped.yaml")


@pytest.fixture(scope="session")
def three_rig() -> Rig:
    return tuner.load_rig(PROBLEMS / "three-balls.yaml")


def degenerate_rig() -> Rig:
    """Two identical balls: equal a_j at every θ0, hence uncontrollable."""
    b = Ball("a", 0.1, 4e-5, 1.8e-3, 1.8e-3)
    return Rig(name="degenerate", balls=(b, Ball("b", 0.1, 4e-5, 1.8e-3, 1.8e-3)),
               magnet=Magnet(math.radians(40)))


@st.composite
def rigs(draw, n_balls=None, servo=None, damping=False, controller=False):
    """Random physically plausible rigs whose balls have a positive equilibrium gap."""
    n = draw(st.integers(1, 4)) if n_balls is None else n_balls
    theta0 = math.radians(draw(st.floats(10, 80)))
    g = 9.81
    balls = []
    for j in range(n):
        m = draw(st.floats(0.01, 0.5))
        dd = draw(st.floats(0.5e-3, 3e-3))
        d = draw(st.floats(0.5e-3, 3e-3))           # equilibrium gap
        k = m * g * (dd + d) ** 2 / math.sin(theta0) ** 2
        c = draw(st.floats(0, 0.5)) if damping else 0.0
        balls.append(Ball(f"b{j}", m, k, dd, d * draw(st.floats(0.9, 1.1)), c))
    use_servo = draw(st.booleans()) if servo is None else servo
    sv = Servo(draw(st.floats(1e-4, 2e-3)), draw(st.floats(5, 100)), draw(st.floats(0.05, 1.0)),
               draw(st.sampled_from(["error", "measurement"]))) if use_servo else None
    ctl = ControllerSpec(draw(st.floats(2e-5, 5e-4)), draw(st.one_of(st.just(0.0), st.floats(1e-5, 1e-3))),
                         draw(st.integers(0, 1))) \
        if controller else None
    return Rig(name="random", balls=tuple(balls), magnet=Magnet(theta0), gravity_m_s2=g, servo=sv, controller=ctl)


def random_gains(rng: np.random.Generator, lin, scale: float = 1.0) -> tuner.Gains:
    """Gains of the magnitude that matters for the rig: kp ~ a/b, kd ~ sqrt(a)/b."""
    a, b = np.max(lin.a), np.min(np.abs(lin.b))
    kp = rng.normal(0, 3 * a / b * scale, lin.n_balls)
    kd = rng.normal(0, 3 * math.sqrt(a) / b * scale, lin.n_balls)
    return tuner.Gains(kp=tuple(kp), kd=tuple(kd))


def placed_gains(lin, poles) -> tuner.Gains:
    """Full-state-feedback gains placing the ideal model's poles (a stable sample of the region)."""
    import control
    K = control.place(lin.A, lin.B, poles)
    return tuner.Gains.from_vector(np.ravel(K))
