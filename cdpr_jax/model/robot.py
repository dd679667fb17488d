"""The robot as a pytree: exit points, platform, cables, pulleys, winches.

A `Robot` is an `equinox.Module` whose array fields are leaves, so a whole robot can be vmapped (a batch of
moduli, of masses, of anchor positions) and differentiated through. Static fields (names, model choices)
are plain Python values. Robot files are validated in `cdpr_jax.model.robot_file` (messages naming the file's
keys); constructing a `Robot` or a `Pulley` (directly, or by `dataclasses.replace`) and `with_modulus`
check what the models need (shapes, model names, moduli and areas > 0 and finite, distinct exits, a
pulley that fits: `0 < radius <= lever_arm`, lever arm plus radius smaller than the frame) and raise
`ValueError`, on concrete values only: under `jit`/`vmap` (tracers) and when JAX rebuilds a robot from
its leaves (`tree_at`, `tree_map`) nothing is checked, so jitted and vmapped code is unaffected.

Symbols follow the papers: `b_i` exit points of the dynamics paper (Eq. 6) are the universal-joint centres
`A_i` of the accuracy paper when the robot has universal-joint pulleys; `C_i` are the winch exits.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

AREA_KINDS = ("metallic", "apparent")
PULLEY_KINDS = ("point", "universal")
DEAD_LENGTH_MODELS = ("elastic", "rigid", "none")
DISTRIBUTION_NAMES = ("min-2-norm", "weighted-2-norm", "min-1-norm", "min-inf-norm", "closed-form",
                      "improved-closed-form", "barycentre", "far-from-bounds")
"""The names of the tension distributions (`cdpr_jax.statics.tension_distribution.DISTRIBUTIONS`, of the
statics wing, which the model does not import; a test checks that they agree); the first is the default."""
DEFAULT_DISTRIBUTION = DISTRIBUTION_NAMES[0]
COINCIDENT_TOL_M = 1e-9
"""Two exits closer than this (m) are coincident."""


def concrete(x) -> np.ndarray | None:
    """`x` as a float numpy array, or None when it has no value yet (a tracer under `jit`/`vmap`, or not a
    number: what JAX puts in a pytree's leaves when it builds one that is not a robot)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return None


def traced(tree) -> bool:
    """Whether any leaf of `tree` is a tracer (under `jit`, `vmap`, `grad`): a concrete call of an entry
    point runs its compiled program instead of being traced into the caller's."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _as_float(x):
    """`x` as a float64 array (numpy when it has a value, the tracer itself under `jit`/`vmap`)."""
    return x if isinstance(x, jax.core.Tracer) else np.asarray(x, dtype=float)


def _optional_float(x):
    return None if x is None else _as_float(x)


def _check_platform(robot, m: int) -> None:
    """The rigid-body platform's fields: attachments (m, 3) and a centre of mass (3,), finite; a symmetric
    positive-definite inertia (3, 3)."""
    B, c, J = (None if x is None else concrete(x) for x in (robot.attachments, robot.cog, robot.inertia))
    if robot.attachments is None and (robot.cog is not None or robot.inertia is not None):
        raise ValueError("Robot.attachments: a centre of mass or an inertia needs the attachment points "
                         "of a rigid-body platform")
    for name, a, shape in (("attachments", B, (m, 3)), ("cog", c, (3,)), ("inertia", J, (3, 3))):
        if a is None:
            continue
        if a.shape != shape:
            raise ValueError(f"Robot.{name}: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"Robot.{name}: must be finite, got {a.tolist()}")
    problem = None if J is None else inertia_problem(J)
    if problem:
        raise ValueError(f"Robot.inertia: {problem}")


def inertia_problem(J: np.ndarray) -> str | None:
    """What is wrong with an inertia tensor `J` (3, 3) (not symmetric, not positive definite), or None."""
    if not np.allclose(J, J.T, rtol=1e-12, atol=1e-12 * max(np.abs(J).max(), 1e-300)):
        return f"must be symmetric, got {J.tolist()}"
    eig = np.linalg.eigvalsh(J)
    if eig.min() <= 0:
        return f"must be positive definite, got eigenvalues {np.round(eig, 12).tolist()}"
    return None


def require_point_mass(robot, what: str) -> None:
    """Raise `ValueError` for a rigid-body platform where `what` models the point mass only (so far: the
    compensated motion)."""
    if robot.rigid_body:
        raise ValueError(
            f"{what}: not available yet for a rigid-body platform (platform.attachments_m), which so far "
            "has the statics, the worst case, the compensation (nominal and robust), the maps, the "
            "orientation workspace, `simulate`, `simulate_batch`, the calibration and the design "
            "optimisation (`docs/robot-file.md`); this model is the point mass's"
        )


def check_positive(name: str, x) -> None:
    """Raise `ValueError` unless every value of `x` is finite and > 0 (skipped for tracers)."""
    a = concrete(x)
    if a is not None and not np.all(np.isfinite(a) & (a > 0)):
        bad = a[~(np.isfinite(a) & (a > 0))]
        raise ValueError(f"{name}: must be > 0 and finite, got {bad.tolist()}")


def _check_choice(name: str, value, options) -> None:
    if value not in options:
        raise ValueError(f"{name}: must be one of {', '.join(map(repr, options))}, got {value!r}")


def check_distribution(d) -> None:
    """`Robot.distribution`: None, a name of `DISTRIBUTION_NAMES`, or a distribution object (an
    `equinox.Module` with a `solve` method, such as `cdpr_jax.statics.tension_distribution.MinNorm(...)`:
    hashable, with a deterministic `repr`, as a static field must be); else `ValueError`. Which object is
    what `statics.tension_distribution.robot_distribution` checks where it is used."""
    if d is None or (isinstance(d, str) and d in DISTRIBUTION_NAMES):
        return
    if isinstance(d, str):
        raise ValueError(f"unknown tension distribution {d!r}; one of {', '.join(DISTRIBUTION_NAMES)}")
    if not (isinstance(d, eqx.Module) and callable(getattr(d, "solve", None))):
        raise ValueError(
            "Robot.distribution: expected None, a name of the tension distributions "
            f"({', '.join(DISTRIBUTION_NAMES)}) or a `Distribution` object, got {d!r}")


def _as_distribution(d):
    """The default's name as None: one setting, one tree structure (the same programs and map digests)."""
    return None if isinstance(d, str) and d == DEFAULT_DISTRIBUTION else d


def _check_shape(name: str, x, shape: tuple) -> None:
    """The trailing axes of `x` must be `shape` (leading axes: a batch of robots)."""
    a = concrete(x)
    if a is None:
        return
    got = a.shape
    if len(got) < len(shape) or got[len(got) - len(shape):] != shape:
        want = "a scalar" if shape == () else f"shape {shape}"
        raise ValueError(f"{name}: expected {want}, got shape {got}")


class Pulley(eqx.Module):
    """Pulley model shared by all cables of a robot.

    `kind="point"`: the cable leaves the frame at the exit point itself (dynamics paper, Sec. 2.2).
    `kind="universal"`: universal-joint pulley of the accuracy paper (Sec. 2.1, Fig. 1-2) with sheave
    radius `r_p`, lever arm `|h_i|`, weight of the moving parts and their centre of gravity `G_i` in the
    pulley frame (centred at the sheave centre `H_i`, `x` along the lever arm), and the largest pulley
    azimuth `|alpha_i|` (rad) about the vertical, measured from the direction towards the robot's centre.
    """

    kind: str = eqx.field(static=True, default="point")
    radius: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    lever_arm: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    weight: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    cog: Float[Array, "3"] = eqx.field(default_factory=lambda: jnp.zeros(3), converter=jnp.asarray)
    alpha_max: Float[Array, ""] = eqx.field(
        default_factory=lambda: jnp.asarray(jnp.pi), converter=jnp.asarray
    )

    def __check_init__(self):
        _check_pulley(self)


def _check_pulley(pulley: Pulley) -> None:
    """`Pulley`'s own checks (also run by `Robot`'s, whose pulley may come from `tree_at`)."""
    _check_choice("Pulley.kind", pulley.kind, PULLEY_KINDS)
    r, h = concrete(pulley.radius), concrete(pulley.lever_arm)
    if r is None or h is None or r.ndim or h.ndim:
        return
    if pulley.kind == "universal":
        check_positive("Pulley.radius", r)
        check_positive("Pulley.lever_arm", h)
        if r > h:
            raise ValueError(
                f"Pulley.radius: must be <= the lever arm {float(h):g} m (the sheave would enclose "
                f"the universal joint), got {float(r):g} m"
            )
    elif not (np.isfinite(r) and np.isfinite(h) and r >= 0 and h >= 0):
        raise ValueError(
            f"Pulley: radius and lever_arm must be >= 0 and finite, got {float(r):g}, {float(h):g}"
        )


class Robot(eqx.Module):
    """A cable-driven parallel robot with `m` cables: a point-mass platform, or a rigid body when
    `attachments` are given (`cdpr_jax.model.pose`).

    Array fields (leaves) are float64 and carry one value per cable where the shape says `m`.
    `E` is Young's modulus on the area `area`, whose meaning (`metallic` A_c of ISO 12076, or `apparent`
    S_c = pi d^2 / 4) is `area_kind`: the product `E * area` is what the tension laws use, and it is the
    same physical stiffness whichever convention is used, provided both come from the same identification
    (dynamics paper, Sec. 3.1).
    """

    exits: Float[Array, "m 3"]
    mass: Float[Array, ""]
    g: Float[Array, ""]
    E: Float[Array, " m"]
    area: Float[Array, " m"]
    linear_mass: Float[Array, " m"]
    breaking_load: Float[Array, " m"]
    tension_min: Float[Array, " m"]
    tension_max: Float[Array, " m"]
    damping: Float[Array, " m"]
    winch_exits: Float[Array, "m 3"]
    frame_min: Float[Array, "3"]
    frame_max: Float[Array, "3"]
    pulley: Pulley
    name: str = eqx.field(static=True, default="robot")
    area_kind: str = eqx.field(static=True, default="metallic")
    dead_length: str = eqx.field(static=True, default="none")
    dead_rigid: Float[Array, ""] = eqx.field(default=0.0, repr=False, converter=_as_float)
    """Internal, set by `batch` only: 1 makes the dead segments of `dead_length = "elastic"` rigid. The
    batched programs see the rigid reading in this form, so that both readings (which differ only in the
    dead segments' stiffness, `EA` or infinite) share one compiled program; users set `dead_length`."""
    attachments: Float[Array, "m 3"] | None = eqx.field(default=None, converter=_optional_float)
    """A rigid-body platform: cable `i` pulls at `b_i = p + R B_i`, `B_i` this row, in the platform frame
    (m; `cdpr_jax.model.pose`). None: the point mass (every cable at `p`)."""
    cog: Float[Array, "3"] | None = eqx.field(default=None, converter=_optional_float)
    """The centre of mass in the platform frame (m; None: the origin)."""
    inertia: Float[Array, "3 3"] | None = eqx.field(default=None, converter=_optional_float)
    """The inertia tensor about the centre of mass, in platform axes (kg m^2; symmetric positive definite;
    None where only statics are asked for)."""
    distribution: object = eqx.field(static=True, default=None, converter=_as_distribution)
    """The tension distribution of every model that distributes the tensions over redundant cables (the
    inverse model, the initial equilibria of the dynamics): None, the default minimum 2-norm
    (`"min-2-norm"`), a name of `DISTRIBUTION_NAMES`, or a `statics.tension_distribution.Distribution`
    object. A static field: it is in the robot's tree structure, so the map digests and the compiled
    programs' keys tell distributions apart. Set it with `with_distribution`."""

    def __check_init__(self):
        _check_choice("Robot.area_kind", self.area_kind, AREA_KINDS)
        _check_choice("Robot.dead_length", self.dead_length, DEAD_LENGTH_MODELS)
        check_distribution(self.distribution)
        _check_pulley(self.pulley)
        exits = concrete(self.exits)
        if exits is None:
            return
        if exits.ndim < 2 or exits.shape[-1] != 3 or exits.shape[-2] < 1:
            raise ValueError(f"Robot.exits: expected shape (m, 3), one row per cable, got {exits.shape}")
        m = exits.shape[-2]
        for name in ("E", "area", "linear_mass", "breaking_load", "tension_min", "tension_max", "damping"):
            _check_shape(f"Robot.{name}", getattr(self, name), (m,))
        _check_shape("Robot.winch_exits", self.winch_exits, (m, 3))
        for name in ("frame_min", "frame_max"):
            _check_shape(f"Robot.{name}", getattr(self, name), (3,))
        for name in ("mass", "g"):
            a = concrete(getattr(self, name))
            if a is not None and a.ndim > exits.ndim - 2:
                raise ValueError(f"Robot.{name}: expected a scalar, got shape {a.shape}")
        for name in ("E", "area", "mass", "g"):
            check_positive(f"Robot.{name}", getattr(self, name))
        if exits.ndim == 2:
            _check_platform(self, m)
        if exits.ndim == 2:
            for i in range(m):
                for j in range(i):
                    if np.linalg.norm(exits[i] - exits[j]) < COINCIDENT_TOL_M:
                        raise ValueError(
                            f"Robot.exits: exits[{i}] coincides with exits[{j}] {exits[j].tolist()}"
                        )
        lo, hi = concrete(self.frame_min), concrete(self.frame_max)
        if lo is None or hi is None or lo.ndim != 1 or hi.ndim != 1:
            return
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"Robot.frame_max: must exceed frame_min componentwise, got {hi} vs {lo}")
        r, h = concrete(self.pulley.radius), concrete(self.pulley.lever_arm)
        if self.pulley.kind == "universal" and r is not None and h is not None and r.ndim == h.ndim == 0:
            if h + r >= np.min(hi - lo):
                raise ValueError(
                    f"Pulley.lever_arm: lever arm + radius ({float(h + r):g} m) must be smaller than the "
                    f"frame's smallest side {float(np.min(hi - lo)):g} m"
                )

    @property
    def n_cables(self) -> int:
        return self.exits.shape[-2]

    @property
    def rigid_body(self) -> bool:
        """A rigid-body platform (attachment points given), whose pose is `(x, y, z, roll, pitch, yaw)`;
        else the point mass, whose pose is `(x, y, z)`."""
        return self.attachments is not None

    @property
    def pose_size(self) -> int:
        """The numbers of a pose: 6 for a rigid body, 3 for the point mass."""
        return 6 if self.rigid_body else 3

    def cable_ends(self, p: Float[Array, "3"], R: Float[Array, "3 3"]) -> Float[Array, "m 3"]:
        """Where each cable pulls on the platform at the pose `(p, R)`: `b_i = p + R B_i` on a rigid body
        (`pose.attachment_points`), `p` for every cable of a point mass."""
        if self.rigid_body:
            from .pose import attachment_points

            return attachment_points(p, R, self.attachments)
        return jnp.broadcast_to(p, (self.n_cables, 3))

    def contains(self, p: Float[Array, "3"], tol: float = 1e-9):
        """Whether the position `p` lies in the frame box (within `tol` m; traceable)."""
        return jnp.all((p >= self.frame_min - tol) & (p <= self.frame_max + tol))

    @property
    def centre_of_mass(self) -> Float[Array, "3"]:
        """`c`, the centre of mass in the platform frame (the origin where none is given)."""
        return jnp.zeros(3) if self.cog is None else self.cog

    @property
    def gravity(self) -> Float[Array, "3"]:
        """Gravity acceleration vector `g u` with `u = -z` (dynamics paper, Eq. 5)."""
        return jnp.array([0.0, 0.0, -1.0]) * self.g

    @property
    def weight(self) -> Float[Array, "3"]:
        """Platform weight `w = m g u`."""
        return self.mass * self.gravity

    def mass_matrix(self, R: Float[Array, "3 3"]) -> Float[Array, "k k"]:
        """The platform's mass matrix: `m I` (3 x 3) for the point mass; a rigid body's 6 x 6 about its origin
        in `(dp, dtheta)`, `dtheta` the small rotation in the base frame (`exp([dtheta]x) R`), the centre of
        mass at `R c`: `[[m I, -m [Rc]x], [m [Rc]x, R J R^T - m [Rc]x^2]]` (needs the inertia `J`)."""
        m = self.mass
        if not self.rigid_body:
            return m * jnp.eye(3)
        from .pose import skew

        S = skew(R @ self.centre_of_mass)
        Iw = R @ self.inertia @ R.T
        return jnp.block([[m * jnp.eye(3), -m * S], [m * S, Iw - m * S @ S]])

    @property
    def EA(self) -> Float[Array, " m"]:
        """Axial rigidity `E S` of each cable (N)."""
        return self.E * self.area

    def for_programs(self, rigid_body: bool = False) -> Robot:
        """The robot as compiled programs see it (the one normalisation, `engine.programs`): without its
        `name` and its `area_kind` (labels: they change nothing they compute), and the rigid dead-length
        reading as the elastic one with `dead_rigid = 1` (a leaf, not a static field), so that a user's
        robot of a preset's structure, the presets of one structure (cogiro, ipanema1), and both readings
        of the dead length, share programs. `rigid_body`: the program
        models a rigid-body platform (else `require_point_mass`)."""
        if not rigid_body:
            require_point_mass(self, "this model")
        rigid = self.dead_length == "rigid" or float(np.asarray(self.dead_rigid)) > 0
        dead_length = "elastic" if self.dead_length in ("elastic", "rigid") else self.dead_length
        return dataclasses.replace(self, name="", area_kind="metallic", dead_length=dead_length,
                                   dead_rigid=np.asarray(float(rigid)))

    def with_modulus(self, E) -> Robot:
        """The same robot with Young's modulus `E` (scalar or one per cable)."""
        check_positive("E", E)
        a = concrete(E)
        if a is not None and a.shape not in ((), (1,), self.E.shape[-1:]):
            raise ValueError(f"E: expected a scalar or one modulus per cable {self.E.shape}, got {a.shape}")
        E = jnp.broadcast_to(jnp.asarray(E, dtype=float), self.E.shape)
        return eqx.tree_at(lambda r: r.E, self, E)

    @property
    def distribution_name(self) -> str:
        """The tension distribution in words, as the JSON outputs record it: its name (`"min-2-norm"` for
        None), or the object's `repr`."""
        d = self.distribution
        return DEFAULT_DISTRIBUTION if d is None else d if isinstance(d, str) else repr(d)

    def with_distribution(self, d) -> Robot:
        """The same robot with the tension distribution `d`: a name of `DISTRIBUTION_NAMES` (an unknown
        one is a `ValueError` listing them), a `Distribution` object, or None (the default). The default's
        name `"min-2-norm"` is stored as None: the same setting, the same programs and map digests."""
        check_distribution(d)
        return dataclasses.replace(self, distribution=d)

    def with_damping(self, c) -> Robot:
        """The same robot with Kelvin-Voigt damping coefficient `c` in Pa.s (dyn. Eq. 9-12)."""
        c = jnp.broadcast_to(jnp.asarray(c, dtype=float), self.damping.shape)
        return eqx.tree_at(lambda r: r.damping, self, c)
