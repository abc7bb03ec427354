"""Stage 3: spectral embedding of a connected similarity graph.

Solves the generalized problem ``L u = lambda D u`` (the paper's ``D^-1 L``,
Shi & Malik) with ``L = D - A``, for the ``n_vectors`` smallest eigenvalues,
through the equivalent symmetric problem on ``N = I - D^-1/2 A D^-1/2``
(``u = D^-1/2 v``). The rows of the eigenvector matrix are then normalised to
unit length (Ng, Jordan & Weiss) and column 1 is the face weight ``y`` the
Cheeger sweep orders faces by.

Solvers (``solver=``):

- ``"dense"``: LAPACK on the dense matrix, used up to 600 nodes.
- ``"eigsh"``: ARPACK shift-invert about a small negative shift, with a
  sparse LU of the shifted operator; fast up to ~100k nodes.
- ``"lobpcg"``: LOBPCG constrained against the known null vector, with a
  pyamg smoothed-aggregation preconditioner (optional dependency); the
  choice of ``"auto"`` above 100k nodes when pyamg is installed.

Every random start vector comes from ``numpy.random.default_rng(seed)``, and
each eigenvector's sign is fixed (largest-magnitude entry positive), so the
output is bit-for-bit repeatable for the same input.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ParameterError

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats, SparseMatrix

__all__ = ["spectral_embedding", "normalize_rows", "fiedler_vector", "choose_solver"]

DENSE_MAX = 600
EIGSH_MAX = 100_000


def _have_pyamg():
    try:
        import pyamg  # noqa: F401
    except ImportError:
        return False
    return True


def choose_solver(n_nodes: int) -> str:
    """Solver name ``"auto"`` resolves to for a graph of ``n_nodes`` nodes."""
    if n_nodes <= DENSE_MAX:
        return "dense"
    if n_nodes <= EIGSH_MAX or not _have_pyamg():
        return "eigsh"
    return "lobpcg"


def _fix_signs(vectors):
    idx = np.argmax(np.abs(vectors), axis=0)
    signs = np.sign(vectors[idx, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return vectors * signs


def spectral_embedding(adjacency: SparseMatrix, n_vectors: int = 2, *, solver: str = "auto",
                       seed: int = 0, tol: float = 1e-8, initial: ArrayLike | None = None,
                       mass: ArrayLike | None = None) -> tuple[Floats, Floats]:
    """Smallest generalized eigenpairs of ``(D - A) u = lambda M u``.

    ``M = D`` (the weighted degree) by default: the paper's ``D^-1 L``. With
    ``mass`` (e.g. face areas) the problem is a mass-matrix eigenproblem whose
    eigenvectors do not depend on how densely a region is tessellated.

    Parameters
    ----------
    adjacency : (n, n) scipy.sparse matrix
        Symmetric non-negative similarity matrix of a *connected* graph.
    n_vectors : int
        Number of eigenpairs (the first is the constant vector, lambda = 0).
    solver : {"auto", "dense", "eigsh", "lobpcg"}
    seed : int
        Seed of the random start vectors.
    tol : float
        Eigensolver tolerance.
    initial : (n,) or (n, j) float array, optional
        Warm start (e.g. the parent's eigenvectors restricted to this part),
        used by the iterative solvers.
    mass : (n,) float array, optional, > 0. Only its proportions matter.

    Returns
    -------
    eigenvalues : (n_vectors,) float64 array, ascending, >= 0 (<= 2 when M = D).
    vectors : (n, n_vectors) float64 array, M-orthonormal columns.
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    n = a.shape[0]
    if n_vectors < 1:
        raise ParameterError(f"n_vectors must be >= 1, got {n_vectors}")
    if n < 2:
        raise ParameterError(f"a graph of {n} node(s) has no cut")
    k = min(n_vectors, n)
    deg = np.asarray(a.sum(axis=1)).ravel()
    if np.any(deg <= 0):
        raise ParameterError("graph has isolated nodes: split connected components first")
    if mass is None:
        m = deg
        dinv = 1.0 / np.sqrt(deg)
        lap = _scaled_laplacian(a, dinv, np.ones(n))
    else:
        m = np.asarray(mass, np.float64)
        if m.shape != (n,) or np.any(m <= 0) or not np.all(np.isfinite(m)):
            raise ParameterError("mass must be a positive finite array, one value per node")
        # Scaled to the degrees' total: eigenvalues of the same magnitude as with M = D.
        m = m * (deg.sum() / m.sum())
        dinv = 1.0 / np.sqrt(m)
        lap = _scaled_laplacian(a, dinv, deg / m)
    name = choose_solver(n) if solver == "auto" else solver
    rng = np.random.default_rng(seed)
    if name == "dense" or k >= n - 1:
        vals, vecs = _dense(lap, k)
    elif name == "eigsh":
        vals, vecs = _eigsh(lap, m, k, rng, tol, initial)
    elif name == "lobpcg":
        vals, vecs = _lobpcg(lap, m, k, rng, tol, initial)
    else:
        raise ParameterError(f"unknown solver {solver!r}: use auto, dense, eigsh or lobpcg")
    order = np.argsort(vals, kind="stable")
    vals, vecs = vals[order], vecs[:, order]
    u = vecs * dinv[:, None]
    # M-normalise: u' M u = 1.
    u /= np.sqrt((u * u * m[:, None]).sum(axis=0))
    vals = np.clip(vals, 0.0, 2.0) if mass is None else np.maximum(vals, 0.0)
    return vals, _fix_signs(u)


def _scaled_laplacian(a, dinv, diagonal):
    """``diag(diagonal) - diag(dinv) A diag(dinv)`` as a CSC matrix, shape (n, n).

    Built from A's arrays in one pass: the same entries, bit for bit and in the
    same order, as the sparse products and difference that state it (each
    entry ``(dinv_i a_ij) dinv_j``; zeros dropped, as scipy's difference does),
    at a third of their cost: it runs for every part of the recursion.
    """
    n = a.shape[0]
    coo = a.tocoo()  # row-major, as the CSR arrays are
    off = -((dinv[coo.row] * coo.data) * dinv[coo.col])
    kept = off != 0
    diag = np.arange(n, dtype=coo.row.dtype)
    rows = np.concatenate([coo.row[kept], diag])
    cols = np.concatenate([coo.col[kept], diag])
    return sp.csc_matrix((np.concatenate([off[kept], diagonal]), (rows, cols)), shape=(n, n))


def _eigsh(lap, m, k, rng, tol, initial):
    """ARPACK shift-invert; on no convergence, LAPACK (up to 4000 nodes) or LOBPCG, with a warning."""
    n = lap.shape[0]
    v0 = rng.standard_normal(n)
    if initial is not None:
        v0 = np.asarray(initial, np.float64).reshape(n, -1)[:, -1] * np.sqrt(m) + 1e-3 * v0
    # A shift far below the spectrum's resolution: weakly attached parts give
    # clusters of eigenvalues ~1e-6 that a shift of -1e-3 cannot separate
    # (ARPACK then crawls); L + 1e-7 I is still safely positive definite.
    sigma = -1e-7
    lu = spla.splu((lap - sigma * sp.identity(n, format="csc")).tocsc(),
                   permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    op = spla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    try:
        return spla.eigsh(lap, k=k, sigma=sigma, which="LM", OPinv=op, v0=v0, tol=tol,
                          maxiter=max(300, 10 * k))
    except spla.ArpackNoConvergence:
        # ARPACK's converged pairs need not be the smallest ones: solve again.
        how = "LAPACK" if n <= 4000 else "LOBPCG"
        warnings.warn(f"ARPACK did not converge on a {n}-node graph; solved with {how} instead",
                      RuntimeWarning, stacklevel=3)
        return _dense(lap, k) if n <= 4000 else _lobpcg(lap, m, k, rng, tol, initial)


def _dense(lap, k):
    """The k smallest eigenpairs of the symmetric operator by LAPACK.

    Only those k (``?syevx``: bisection and inverse iteration): on the parts of
    the 19 meshes of benchmarks/cgal_speed.py a third of the time of the full
    decomposition, the eigenvectors within 2e-13 of it.
    """
    return scipy.linalg.eigh(lap.toarray(), subset_by_index=(0, k - 1), driver="evx")


def _lobpcg(lap, m, k, rng, tol, initial):
    """LOBPCG on the symmetric problem, deflating the known null vector ``sqrt(m)``.

    Preconditioned by pyamg's smoothed aggregation when installed (the
    ``fast`` extra), else by the diagonal. Residuals are checked: a result
    that did not converge is used with a RuntimeWarning saying so.
    """
    n = lap.shape[0]
    lap = sp.csr_matrix(lap)
    null = np.sqrt(m)[:, None]
    null /= np.linalg.norm(null)
    shifted = lap + 1e-4 * sp.identity(n, format="csr")  # the preconditioner needs it definite
    if _have_pyamg():
        import pyamg

        precond = pyamg.smoothed_aggregation_solver(shifted, max_coarse=500).aspreconditioner()
    else:
        precond = sp.diags(1.0 / shifted.diagonal())
    j = max(k - 1, 1)
    x = rng.standard_normal((n, j))
    if initial is not None:
        init = np.asarray(initial, np.float64).reshape(n, -1) * np.sqrt(m)[:, None]
        c = min(init.shape[1], j)
        x[:, :c] = init[:, -c:] + 1e-3 * x[:, :c]
    tol = max(tol, 1e-6)
    with warnings.catch_warnings():
        # scipy warns on every run that stops at maxiter; the residuals are checked below.
        warnings.filterwarnings("ignore", message=".*(not reaching|Exited at iteration).*")
        vals, vecs = spla.lobpcg(lap, x, M=precond, Y=null, tol=tol, maxiter=400, largest=False)
    vals = np.atleast_1d(vals)
    resid = np.linalg.norm(lap @ vecs - vecs * vals, axis=0)
    if np.any(resid > 1e3 * tol * np.maximum(1.0, np.abs(vals))):
        warnings.warn(f"LOBPCG did not fully converge on a {n}-node graph (largest residual "
                      f"{resid.max():.1e}); the cut may be less precise", RuntimeWarning, stacklevel=3)
    vals = np.concatenate([[0.0], vals])[:k]
    vecs = np.concatenate([null, vecs], axis=1)[:, :k]
    return vals, vecs


def normalize_rows(vectors: ArrayLike) -> Floats:
    """Scale each row to unit Euclidean length (Ng, Jordan & Weiss); zero rows stay zero.

    Parameters
    ----------
    vectors : (n, k) float array

    Returns
    -------
    (n, k) float64 array.
    """
    v = np.asarray(vectors, np.float64)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def fiedler_vector(adjacency: SparseMatrix, n_vectors: int = 2, *, solver: str = "auto",
                   seed: int = 0, initial: ArrayLike | None = None, normalize: bool = True,
                   mass: ArrayLike | None = None) -> tuple[Floats, Floats, Floats]:
    """Face weight ``y``: column 1 of the (row-normalised) spectral embedding.

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix of a connected graph.
    n_vectors : int >= 2, eigenvectors in the embedding (2 for a 2-way cut).
    solver, seed, initial, mass : see :func:`spectral_embedding`.
    normalize : bool, apply the Ng-Jordan-Weiss row normalisation.

    Returns
    -------
    y : (n,) float64 array.
    vectors : (n, n_vectors) float64 array, the raw embedding.
    eigenvalues : (n_vectors,) float64 array.
    """
    if n_vectors < 2:
        raise ParameterError(f"n_vectors must be >= 2 for a cut, got {n_vectors}")
    vals, vecs = spectral_embedding(adjacency, n_vectors, solver=solver, seed=seed,
                                    initial=initial, mass=mass)
    emb = normalize_rows(vecs) if normalize else vecs
    return emb[:, 1].copy(), vecs, vals
