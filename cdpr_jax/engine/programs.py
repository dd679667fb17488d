"""The program catalogue: every compiled program of the package is declared here, once, by name.

A program is a jitted, vmapped function of `(shared, rows)` (or of one problem) stored through
`cdpr_jax.engine.exported.Exported`: the first call with an argument structure exports and compiles it, a
later
process loads it without tracing. Its key is the program's name and static settings (`static`: a solver
object, search or least-squares settings), the structure of its arguments (the robot's structure, not its
values: models pass `robot.for_programs()`, the one normalisation of a robot for compiled programs) and
its bucket (the rows' padded size, chosen by `engine.rows`). The models above the engine (batch, design,
calibration) get their programs from `program(name, build, static)`: one instance per (name, static) in
a process, built once, so no module keeps its own cache of compiled functions. `cdpr-jax cache info`
lists what the catalogue's programs left in the persistent cache.

The engine knows nothing of cables: the catalogue holds names, documentation and builders it is given.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from .exported import Exported

CATALOGUE: dict[str, str] = {
    "inverse": "the inverse geometric model over rows of poses (acc. Sec. 2.1; `batch.inverse_batch`)",
    "rigid_start": "the rigid warm start of the direct model from the inverse model's rows",
    "direct": "the direct geometrico-catenary model over rows of (lengths, moduli, warm start), one per "
              "solver program (acc. Sec. 2.2, Eq. 20; `batch.direct_batch`; a Newton loop's step budget "
              "is an argument)",
    "evaluate": "the worst-case objective and its implicit gradient over rows (acc. Eq. 25; "
                "`batch.evaluate_batch`, every stage of the worst-case search, Omega, the vertex check)",
    "workspace_terms": "the workspace tests and metrics of the straight or the sagging cables over rows of "
                       "poses (capacity margins, closure, condition, interference, stiffness; "
                       "`batch.workspace_terms_batch`)",
    "compensate": "the compensated lengths over rows of desired poses (`batch.compensate_batch`)",
    "robust": "the robust compensation over rows of desired poses (`batch.robust_compensate_batch`)",
    "design_terms": "the design objective's per-pose terms and their gradients (`design.terms_from_roots`)",
    "sensitivities": "dp/dx of the direct model at candidate poses (`calibration.sensitivities`)",
    "calibrate": "one least-squares calibration through the direct model (`calibration.calibrate`)",
    "simulate": "the dynamics model along one trajectory with one tension law (dyn. Sec. 3; "
                "`dynamics.ode.simulate` on concrete inputs: `cdpr-jax simulate`, `run --study "
                "dynamics`)",
    "simulate_batch": "the dynamics model over a batch of robot parameters (`dynamics.ode.simulate_batch` on "
                      "concrete inputs, one device)",
    "check_path": "the desired path's checks at the output times (`dynamics.ode.check_path` on concrete "
                  "inputs)",
}
"""Every program of the package, by name: what it computes and who calls it."""

_PROGRAMS: dict[tuple, Exported] = {}
_GUARD = threading.Lock()


def program(name: str, build: Callable[[], Callable], static=None) -> Exported:
    """The catalogue's program `name` for the static settings `static` (hashable): `build()` returns the
    jitted function, called once per (name, static) in this process."""
    if name not in CATALOGUE:
        raise KeyError(f"program {name!r} is not declared in engine.programs.CATALOGUE")
    key = (name, static)
    with _GUARD:
        if key not in _PROGRAMS:
            _PROGRAMS[key] = Exported(name, build(), static=static)
        return _PROGRAMS[key]


def built() -> list[tuple[str, object]]:
    """The (name, static) of every program built in this process."""
    return list(_PROGRAMS)
