"""Shared fixtures: the illustrative 3-cable robot of the dynamics paper (built directly with `Robot(...)`),
the `am15` preset of the accuracy paper, its Young's-modulus box and an independent vertex reference.

The illustrative robot: the paper gives `b2 = (0, -50, 50)`, `b3 = (86.60, 0, 50)`, the mass and the cable;
its text loses `b1`. We use `b1 = (0, 50, 50)`, which closes the equilateral triangle whose centroid lies
above `P1 = (28.86, 0, 5)` and reproduces the paper's `l_i0 = 73.2 m` and `T_i0 = 1594.1 N` for 300 kg with
`g = 9.8 m/s^2` (see `docs/reproduction.md`, "Missing exit point b1").

Compiled programs are cached by JAX per function, solver and shape (and on disk by the package's persistent
cache and its exported programs, which subprocesses share through the environment). The fixtures below are
session-scoped, and the reference solves go through the package's batched functions at their default call
size (`engine.SMALL` rows, the size of every batched solve of the package: one bucket), so that the test
files, the CLI and the maps share their compiled functions.
"""

import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (first: float64 on, persistent compilation cache set before JAX loads)
from cdpr_jax import Pulley, Robot
from cdpr_jax.model.trajectory import Helix

ILLUSTRATIVE_EXITS = np.array([(0.0, 50.0, 50.0), (0.0, -50.0, 50.0), (86.60, 0.0, 50.0)])
E_NOM = 102.2e9
AREA = 7.1675e-6
BREAKING = 10290.0

REL = 0.3  # the accuracy paper's modulus box, E_nom +- 30 % (acc. Eq. 23)


def build_robot(exits=ILLUSTRATIVE_EXITS, *, mass=300.0, g=9.8, E=E_NOM, area=AREA, damping=0.0,
                tension_min=0.0, tension_max=BREAKING) -> Robot:
    exits = np.asarray(exits, dtype=float)
    m = exits.shape[0]
    full = lambda x: np.broadcast_to(np.asarray(x, dtype=float), (m,)).copy()  # noqa: E731
    return Robot(
        exits=exits, mass=np.asarray(mass, dtype=float), g=np.asarray(g, dtype=float), E=full(E),
        area=full(area), linear_mass=full(0.0), breaking_load=full(BREAKING), tension_min=full(tension_min),
        tension_max=full(tension_max), damping=full(damping), winch_exits=exits.copy(),
        frame_min=np.array([-10.0, -60.0, 0.0]), frame_max=np.array([100.0, 60.0, 50.0]), pulley=Pulley(),
        name="illustrative3-test",
    )


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """After each test file, drop the compiled programs this process holds (`jax.clear_caches`). XLA's CPU
    executables each hold memory mappings; a worker that kept the ~1000 programs of half the suite reached
    Linux's `vm.max_map_count` (65530): 61604 mappings, then a segmentation fault or an abort inside an
    XLA compile. The next file loads what it needs from the persistent cache."""
    yield
    import jax

    jax.clear_caches()


@pytest.fixture(scope="session")
def make_robot():
    """Factory: `make_robot(**overrides)` builds a variant of the illustrative robot."""
    return build_robot


@pytest.fixture(scope="session")
def robot():
    return build_robot()


@pytest.fixture(scope="session")
def helix():
    """The paper's illustrative helix (dyn. Eq. 13), 50 s, three turns."""
    return Helix(R=5.0, pitch=0.5, beta0=23.86, beta1=0.0, beta2=5.0, t_sim=50.0,
                 coeffs=(0.0, 0.0, 0.0, 60 * np.pi, -90 * np.pi, 36 * np.pi))


@pytest.fixture(scope="session")
def short_helix():
    """A small, quick helix (one turn of radius 0.5 m in 5 s) starting at (28.86, 0, 5)."""
    return Helix(R=0.5, pitch=0.05, beta0=28.36, beta1=0.0, beta2=5.0, t_sim=5.0,
                 coeffs=(0.0, 0.0, 0.0, 20 * np.pi, -30 * np.pi, 12 * np.pi))


# ------------------------------------------------------------------------ the accuracy paper's robot


@pytest.fixture(scope="session")
def am15():
    """The accuracy paper's 4-cable robot (preset `am15`)."""
    return cdpr_jax.load_robot("am15").robot


@pytest.fixture(scope="session")
def E_nom(am15):
    return np.asarray(am15.E, dtype=float)


@pytest.fixture(scope="session")
def ebox(am15):
    """The modulus box `E_nom (1 +- REL)` (4 parameters, 16 vertices)."""
    from cdpr_jax.uncertainty import box as unc

    return unc.modulus_box(am15, REL)


@pytest.fixture(scope="session")
def ebox_vertices(E_nom):
    """`(U, E)`: the 16 vertices of the modulus box in normalised coordinates (first coordinate slowest)
    and their moduli, written here in numpy (not `uncertainty.vertices` / `Box.from_unit`)."""
    U = np.array(np.meshgrid(*[[0.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    return U, (1 - REL) * E_nom + U * (2 * REL * E_nom)


@pytest.fixture(scope="session")
def reference(am15):
    """Independent reference of the direct model at one pose: `reference(p_ini, E, robot=am15)` solves
    `batch.direct_batch` (Newton, then Dogleg on the rows that did not converge) for the rows of moduli
    `E (n, m)` (`n <= engine.SMALL`; `robot`: `am15` with other parameters set in numpy by the caller), at the
    lengths of the nominal `am15`'s inverse model at `p_ini`, started from that inverse model. The moduli
    are given directly (never through `Box.from_unit`). Returns the `DirectGeometry` rows (host arrays).
    One call size, so one compile for every test file."""
    import jax

    from cdpr_jax import batch
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.engine import SMALL

    def call(p_ini, E, *, robot=None, strategy=MAPS, cap=SMALL):
        E = np.atleast_2d(np.asarray(E, dtype=float))
        n = len(E)
        assert n <= SMALL  # one call of the default size
        inv = batch.inverse_batch(am15, np.asarray(p_ini, dtype=float).reshape(1, 3))
        assert bool(inv.accessible[0]), p_ini
        rows = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), n, axis=0), inv)
        return batch.direct_batch(am15 if robot is None else robot, rows.lengths, E, rows, strategy=strategy,
                                  cap=cap)

    return call


# the longest files first (CPU seconds from an empty cache, 2 workers: notebooks ~340, readme ~260, statics
# ~170, cli ~120, workspace ~95, uncertainty ~90, dynamics ~80). Under pytest-xdist 3.x this order only holds
# with `-n 0`: `--dist loadfile` sorts the files by their number of tests (`--loadscope-reorder`, on by
# default), so the notebooks start mid-run, when the programs they share are cached. Forcing this order
# there (`config.option.loadscopereorder = False`) balanced the workers (954 / 938 s) but was slower: 16:16
# wall, notebooks 427 s and workspace 132 s, both started beside the files that compile the same programs
# (2026-12-23, 2 cores, against 12:52 for the default order on an earlier, quieter run)
_LONG_FIRST = ("test_notebooks.py", "test_readme.py", "test_statics.py", "test_cli.py", "test_workspace.py",
               "test_uncertainty.py", "test_dynamics.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def _compile_log():
    """`CDPR_JAX_COMPILE_LOG=PATH`: append one JSON line per XLA compile of `CDPR_JAX_COMPILE_LOG_MIN_S`
    seconds or more (default 0.5; 0 logs every program, the single operations too) in this process: the
    test running it, the jitted function's name, seconds, and where it was called from (the innermost
    frame in cdpr_jax or tests), to find what the suite compiles. Off by default; timings are for
    `benchmarks/`, this only counts."""
    import json
    import os
    import traceback

    path = os.environ.get("CDPR_JAX_COMPILE_LOG")
    if not path:
        return
    import jax

    least = float(os.environ.get("CDPR_JAX_COMPILE_LOG_MIN_S", "0.5"))
    here = ("/cdpr_jax/", "/tests/", "/benchmarks/")

    def caller() -> str:
        for frame in reversed(traceback.extract_stack()[:-3]):
            if any(h in frame.filename for h in here) and "conftest" not in frame.filename:
                name = frame.filename.split("/cdpr_jax/")[-1] if "/cdpr_jax/" in frame.filename else (
                    frame.filename.rsplit("/", 2)[-2] + "/" + frame.filename.rsplit("/", 1)[-1])
                return f"{name}:{frame.lineno}"
        return "?"

    def listener(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration" and duration >= least:
            test = os.environ.get("PYTEST_CURRENT_TEST", "").split(" ")[0]
            line = {"test": test, "fun": kw.get("fun_name"), "s": round(duration, 3), "at": caller()}
            with open(path, "a") as f:
                f.write(json.dumps(line) + "\n")

    jax.monitoring.register_event_duration_secs_listener(listener)


_compile_log()
