"""LAPACK one row at a time: the package's dense solves that stay with LAPACK (the dense Jacobians of the
optimistix solves: `Dogleg`, the compensation, the straight cables; 40 to 60 unknowns), each call given
one row's matrix only.

Why: jaxlib 0.10's batched LAPACK kernels (`lu`, `triangular_solve`, `svd`, `eigh`, ...) split a batch of
more than about `2e5 / n^3` matrices (two 45 x 45 ones, 584 of 7 x 7) over the XLA CPU intra-op thread pool
(`ParallelBatchMap`) and block the calling thread until the parts are done. The thunk runtime runs a while
loop's body on that pool's workers, so where every worker sits in such a kernel at once (two host devices on
two cores, `--xla_force_host_platform_device_count=2`, each device in its own solve) nothing is left to
run the parts and the process waits forever. A batch of one matrix is never split.

`rowwise(fn)` keeps `fn` as it is on one row and, under `vmap` (the batch engine's rows), runs it over the
rows in a `lax.map`: the same LAPACK calls on the same matrices, so the same results to the bit, and as
fast on a CPU. It has no derivative rule (`jax.custom_batching.custom_vmap`): use it where nothing is
differentiated (inside a solver's loop: the package's derivatives are the implicit function theorem's),
or on `lax.stop_gradient` inputs. Small systems written out in JAX instead: `block_arrow.pivoted_solve`.
"""

from __future__ import annotations

import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx
import lineax.internal as lxi


def rowwise(fn):
    """`fn` (a function of arrays or pytrees of arrays) whose batching under `vmap` is a `lax.map` over the
    mapped axis: every call inside `fn` sees one row (see the module docstring). No derivatives."""
    f = jax.custom_batching.custom_vmap(fn)

    @f.def_vmap
    def _rule(axis_size, in_batched, *args):
        del axis_size
        leaves, tree = jax.tree_util.tree_flatten(args)
        flags = jax.tree_util.tree_leaves(in_batched)

        def one(batched):
            it = iter(batched)
            row = [next(it) if b else x for x, b in zip(leaves, flags, strict=True)]
            return f(*jax.tree_util.tree_unflatten(tree, row))

        out = jax.lax.map(one, [x for x, b in zip(leaves, flags, strict=True) if b])
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return f


# (only array arguments: `custom_vmap` traces every argument it is given, defaults included)
_lu_factor = rowwise(lambda a: jsl.lu_factor(a))
_lu_solve = {0: rowwise(lambda lu, piv, b: jsl.lu_solve((lu, piv), b, trans=0)),
             1: rowwise(lambda lu, piv, b: jsl.lu_solve((lu, piv), b, trans=1))}


class RowwiseLU(lx.LU):
    """lineax's `LU` (what optimistix's `Newton` and `Dogleg` pick for a square Jacobian), its factorisation
    and solves one row at a time under `vmap` (`rowwise`): the same results, no batched LAPACK call. For
    a solver's own steps (`linear_solver=`), which are never differentiated."""

    def init(self, operator, options):
        del options
        if operator.in_size() != operator.out_size():
            raise ValueError("RowwiseLU: a square operator only (as lineax's LU)")
        packed = lxi.pack_structures(operator)
        if lx.is_diagonal(operator):
            lu = operator.as_matrix(), jnp.arange(operator.in_size(), dtype=jnp.int32)
        else:
            lu = _lu_factor(operator.as_matrix())
        return lu, packed, eqxi.Static(False)

    def compute(self, state, vector, options):
        del options
        (lu, piv), packed, transpose = state
        x = _lu_solve[1 if transpose.value else 0](lu, piv, lxi.ravel_vector(vector, packed))
        return lxi.unravel_solution(x, packed), lx.RESULTS.successful, {}
