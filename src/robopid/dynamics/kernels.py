"""Compiled kernels of the Rodrigues-approach equations of motion (paper Section II).

Everything here works on a *packed* parameter array ``P`` of shape (n + 1, 20), built by
:func:`pack_model` from a :class:`~robopid.dynamics.model.ChainModel`:

* row i < n: ``[0:3]`` reference axis e_i, ``[3]`` ξ_i (1 prismatic, 0 revolute),
  ``[4:7]`` ρ_ii = O_i O_{i+1}, ``[7:10]`` O_i C_i, ``[10]`` m_i, ``[11:20]`` J_Ci (row-major);
* row n: ``[0:3]`` O_1 in the base frame, ``[3:6]`` gravity vector g.

All reference vectors are given at q = 0, where every body frame is parallel to the base frame.

Construction (paper eqs 4–8):

* rotation of body i by Rodrigues' formula, R_i = Rod(e_i(q), ξ̄_i q^i) R_{i−1}, with the
  current axis e_i(q) = R_{i−1} e_i;
* quasi-base vectors T_α(i) = ξ̄_α e_α × (C_i − O_α) + ξ_α e_α and Ω_α(i) = ξ̄_α e_α for α ≤ i
  (eqs 5–6; C_i − O_α = Σ_{k=α}^{i} (ρ_kk + ξ_k e_k q^k) + ρ_i);
* metric tensor a_αβ = Σ_i m_i T_α(i)·T_β(i) + Ω_α(i)·J_Ci Ω_β(i) (eq 4);
* analytic derivatives of the quasi-base vectors (ω_γ = ξ̄_γ e_γ):
  ∂T_α(i)/∂q^γ = ω_γ × T_α(i) for γ < α, ω_α × T_γ(i) for α ≤ γ ≤ i, 0 for γ > i;
  ∂Ω_α/∂q^γ = ω_γ × ω_α for γ < α, else 0;  ∂J_Ci/∂q^γ = [ω_γ]× J_Ci − J_Ci [ω_γ]× for γ ≤ i;
  from which ∂a_αβ/∂q^γ and the Christoffel symbols of the first kind (eq 7);
* generalized gravity Q^g_γ = Σ_i m_i g·T_γ(i) (since ∂C_i/∂q^γ = T_γ(i)).

The forward-dynamics path contracts the Christoffel symbols with q̇ without forming the
n³ tensor: Σ_αβ Γ_αβ,γ q̇^α q̇^β = (Ȧ q̇)_γ − ½ ∂(q̇ᵀ A q̇)/∂q^γ, both evaluated from the same
analytic derivatives of T and Ω (O(n²) work instead of O(n⁴)). The tests check it against the
full tensor.

The functions are plain Python made fast by numba when it is installed (``cache=True``);
without numba they run, slowly, as Python.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a hard dependency of the package, but keep the kernels importable without it
    from numba import njit as _numba_njit

    def njit(func):
        return _numba_njit(cache=True, nogil=True)(func)

    def njit_inline(func):
        return _numba_njit(cache=True, nogil=True, inline="always")(func)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only on hosts without numba

    def njit(func):
        return func

    njit_inline = njit
    HAVE_NUMBA = False

PACKED_COLUMNS = 20


def pack_model(model) -> np.ndarray:
    """Packed parameter array (n + 1, 20) of a ChainModel (see module docstring)."""
    n = model.n
    packed = np.zeros((n + 1, PACKED_COLUMNS))
    packed[:n, 0:3] = model.axis
    packed[:n, 3] = model.prismatic
    packed[:n, 4:7] = model.joint_to_next
    packed[:n, 7:10] = model.joint_to_com
    packed[:n, 10] = model.mass
    packed[:n, 11:20] = model.inertia_com.reshape(n, 9)
    packed[n, 0:3] = model.first_joint_origin
    packed[n, 3:6] = model.gravity
    return packed


# ---------------------------------------------------------------------------------------------
# small vector helpers


@njit_inline
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit_inline
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit_inline
def _matvec(m, v, out):
    for r in range(3):
        out[r] = m[r, 0] * v[0] + m[r, 1] * v[1] + m[r, 2] * v[2]


# ---------------------------------------------------------------------------------------------
# kinematics: rotations by Rodrigues' formula, points, quasi-base vectors


@njit
def kinematics_into(P, q, E, W, O, C, J, T, work):
    """Fill E, W, O, C, J, T (see :func:`kinematics`) in place; ``work`` is a (4, 3, 3) scratch."""
    n = P.shape[0] - 1
    R = work[0]
    Rn = work[1]
    Rod = work[2]
    K = work[3]
    for r in range(3):
        for k in range(3):
            R[r, k] = 1.0 if r == k else 0.0
    tmp = Rn[0]  # reused as a 3-vector after the rotations are done
    for r in range(3):
        O[0, r] = P[n, r]
    for i in range(n):
        xi = P[i, 3]
        # current axis e_i(q) = R_{i-1} e_i
        for r in range(3):
            E[i, r] = R[r, 0] * P[i, 0] + R[r, 1] * P[i, 1] + R[r, 2] * P[i, 2]
            W[i, r] = (1.0 - xi) * E[i, r]
        theta = (1.0 - xi) * q[i]
        if theta != 0.0:
            # Rodrigues' formula: Rod(e, θ) = I + sin θ [e]× + (1 − cos θ) [e]×²
            ex, ey, ez = E[i, 0], E[i, 1], E[i, 2]
            K[0, 0] = 0.0
            K[0, 1] = -ez
            K[0, 2] = ey
            K[1, 0] = ez
            K[1, 1] = 0.0
            K[1, 2] = -ex
            K[2, 0] = -ey
            K[2, 1] = ex
            K[2, 2] = 0.0
            s = math.sin(theta)
            c1 = 1.0 - math.cos(theta)
            for r in range(3):
                for k in range(3):
                    kk = K[r, 0] * K[0, k] + K[r, 1] * K[1, k] + K[r, 2] * K[2, k]
                    Rod[r, k] = (1.0 if r == k else 0.0) + s * K[r, k] + c1 * kk
            for r in range(3):
                for k in range(3):
                    Rn[r, k] = Rod[r, 0] * R[0, k] + Rod[r, 1] * R[1, k] + Rod[r, 2] * R[2, k]
            for r in range(3):
                for k in range(3):
                    R[r, k] = Rn[r, k]
        # body origin B_i = O_i + ξ_i e_i q^i; next joint and centre of mass fixed in body i
        for r in range(3):
            b = O[i, r] + xi * E[i, r] * q[i]
            O[i + 1, r] = b + R[r, 0] * P[i, 4] + R[r, 1] * P[i, 5] + R[r, 2] * P[i, 6]
            C[i, r] = b + R[r, 0] * P[i, 7] + R[r, 1] * P[i, 8] + R[r, 2] * P[i, 9]
        # J_i = R_i J_Ci R_iᵀ (two 3×3 products; Rod is free as scratch here)
        for r in range(3):
            for b2 in range(3):
                Rod[r, b2] = R[r, 0] * P[i, 11 + b2] + R[r, 1] * P[i, 14 + b2] + R[r, 2] * P[i, 17 + b2]
        for r in range(3):
            for k in range(3):
                J[i, r, k] = Rod[r, 0] * R[k, 0] + Rod[r, 1] * R[k, 1] + Rod[r, 2] * R[k, 2]
    # quasi-base vectors (eq 5)
    d = Rn[1]
    for i in range(n):
        for a in range(i + 1):
            xa = P[a, 3]
            for r in range(3):
                d[r] = C[i, r] - O[a, r]
            _cross(W[a], d, tmp)
            for r in range(3):
                T[i, a, r] = tmp[r] + xa * E[a, r]
        for a in range(i + 1, n):
            for r in range(3):
                T[i, a, r] = 0.0


@njit
def kinematics(P, q):
    """Current axes, joint points, centres of mass, inertias and quasi-base vectors.

    Returns:
        E (n, 3) current unit axes e_α(q); W (n, 3) ω_α = ξ̄_α e_α;
        O (n + 1, 3) joint points O_1..O_n and the tool point O_{n+1}, m;
        C (n, 3) centres of mass, m; J (n, 3, 3) inertia about C_i in base axes, kg·m²;
        T (n, n, 3) with T[i, α] = T_α(i) (zero for α > i).
    """
    n = P.shape[0] - 1
    E = np.empty((n, 3))
    W = np.empty((n, 3))
    O = np.empty((n + 1, 3))
    C = np.empty((n, 3))
    J = np.empty((n, 3, 3))
    T = np.empty((n, n, 3))
    kinematics_into(P, q, E, W, O, C, J, T, np.empty((4, 3, 3)))
    return E, W, O, C, J, T


@njit
def mass_matrix_into(P, W, J, T, A, jw):
    """Metric tensor a_αβ (eq 4) into A (n, n); ``jw`` is a 3-vector scratch."""
    n = P.shape[0] - 1
    for a in range(n):
        for b in range(n):
            A[a, b] = 0.0
    for i in range(n):
        m = P[i, 10]
        Ji = J[i]
        for b in range(i + 1):
            _matvec(Ji, W[b], jw)
            for a in range(b + 1):
                A[a, b] += m * _dot(T[i, a], T[i, b]) + _dot(W[a], jw)
    for b in range(n):
        for a in range(b):
            A[b, a] = A[a, b]


@njit
def mass_matrix_from(P, W, J, T):
    """Metric tensor a_αβ (eq 4) from kinematics outputs, shape (n, n)."""
    n = P.shape[0] - 1
    A = np.empty((n, n))
    mass_matrix_into(P, W, J, T, A, np.empty(3))
    return A


@njit
def gravity_into(P, T, Qg):
    """Generalized gravity forces Q^g_γ = Σ_i m_i g·T_γ(i) into Qg (n,)."""
    n = P.shape[0] - 1
    g = P[n, 3:6]
    for a in range(n):
        Qg[a] = 0.0
    for i in range(n):
        m = P[i, 10]
        for a in range(i + 1):
            Qg[a] += m * _dot(g, T[i, a])


@njit
def gravity_from(P, T):
    """Generalized gravity forces Q^g_γ = Σ_i m_i g·T_γ(i), shape (n,)."""
    Qg = np.empty(P.shape[0] - 1)
    gravity_into(P, T, Qg)
    return Qg


@njit
def bias_into(P, qd, W, J, T, h, Wp, S, Td, scratch):
    """Σ_αβ Γ_αβ,γ q̇^α q̇^β = (Ȧ q̇)_γ − ½ ∂(q̇ᵀAq̇)/∂q^γ into h (n,) (= C(q, q̇) q̇).

    Scratch: Wp, S (n + 1, 3), Td (n, 3), scratch (10, 3).
    """
    n = P.shape[0] - 1
    for a in range(n):
        h[a] = 0.0
    # prefix angular velocities: Wp[a + 1] = Σ_{γ ≤ a} ω_γ q̇^γ, Wp[0] = 0
    for r in range(3):
        Wp[0, r] = 0.0
    for a in range(n):
        for r in range(3):
            Wp[a + 1, r] = Wp[a, r] + W[a, r] * qd[a]
    vdot = scratch[0]
    wdot = scratch[1]
    v = scratch[2]
    w = scratch[3]
    jw = scratch[4]
    jdw = scratch[5]
    jwd = scratch[6]
    t1 = scratch[7]
    t2 = scratch[8]
    t3 = scratch[9]
    for i in range(n):
        m = P[i, 10]
        Ji = J[i]
        # suffix sums S[a] = Σ_{γ=a}^{i} T_γ(i) q̇^γ
        for r in range(3):
            S[i + 1, r] = 0.0
        for a in range(i, -1, -1):
            for r in range(3):
                S[a, r] = S[a + 1, r] + T[i, a, r] * qd[a]
        for r in range(3):
            v[r] = S[0, r]
            w[r] = Wp[i + 1, r]
        # Ṫ_α(i) = Wp[α] × T_α(i) + ω_α × S[α];  v̇' = Σ Ṫ_β q̇^β;  ω̇' = Σ (Wp[β] × ω_β) q̇^β
        for r in range(3):
            vdot[r] = 0.0
            wdot[r] = 0.0
        for a in range(i + 1):
            _cross(Wp[a], T[i, a], t1)
            _cross(W[a], S[a], t2)
            _cross(Wp[a], W[a], t3)
            for r in range(3):
                Td[a, r] = t1[r] + t2[r]
                vdot[r] += Td[a, r] * qd[a]
                wdot[r] += t3[r] * qd[a]
        _matvec(Ji, w, jw)
        _matvec(Ji, wdot, jwd)
        # J̇ ω = ω × (J ω) − J (ω × ω) = ω × (J ω)
        _cross(w, jw, jdw)
        for g in range(i + 1):
            # (Ȧ q̇)_γ contribution of body i
            _cross(Wp[g], W[g], t3)  # Ω̇_γ
            adot = m * (_dot(Td[g], v) + _dot(T[i, g], vdot)) + _dot(t3, jw) + _dot(W[g], jdw) + _dot(W[g], jwd)
            # ½ ∂(q̇ᵀAq̇)/∂q^γ contribution of body i
            _cross(W[g], S[g + 1], t2)  # ω_γ × Σ_{α>γ} T_α q̇^α
            _cross(Wp[g + 1], T[i, g], t1)  # (Σ_{α≤γ} ω_α q̇^α) × T_γ
            for r in range(3):
                t2[r] += t1[r]  # ∂_γ v_i
            dke = m * _dot(v, t2)
            for r in range(3):
                t1[r] = w[r] - Wp[g + 1, r]
            _cross(W[g], t1, t3)  # ∂_γ ω_i
            dke += _dot(jw, t3)
            # ½ ω·(∂_γ J) ω = ½ [ω·(ω_γ × Jω) − (Jω)·(ω_γ × ω)] = ω·(ω_γ × Jω)
            _cross(W[g], jw, t1)
            dke += _dot(w, t1)
            h[g] += adot - dke


@njit
def bias_from(P, qd, W, J, T):
    """Σ_αβ Γ_αβ,γ q̇^α q̇^β, shape (n,) (= C(q, q̇) q̇)."""
    n = P.shape[0] - 1
    h = np.empty(n)
    bias_into(P, qd, W, J, T, h, np.empty((n + 1, 3)), np.empty((n + 1, 3)), np.empty((n, 3)), np.empty((10, 3)))
    return h


@njit
def metric_derivative_from(P, W, J, T):
    """dA[γ, α, β] = ∂a_αβ/∂q^γ from the analytic derivatives of T, Ω and J, shape (n, n, n)."""
    n = P.shape[0] - 1
    dA = np.zeros((n, n, n))
    dTa = np.empty(3)
    dTb = np.empty(3)
    dWa = np.empty(3)
    dWb = np.empty(3)
    jwb = np.empty(3)
    jdwb = np.empty(3)
    t1 = np.empty(3)
    dJwb = np.empty(3)
    for i in range(n):
        m = P[i, 10]
        Ji = J[i]
        for g in range(i + 1):
            for a in range(i + 1):
                # ∂T_α(i)/∂q^γ
                if g < a:
                    _cross(W[g], T[i, a], dTa)
                    _cross(W[g], W[a], dWa)
                else:
                    _cross(W[a], T[i, g], dTa)
                    dWa[0] = 0.0
                    dWa[1] = 0.0
                    dWa[2] = 0.0
                for b in range(a, i + 1):
                    if g < b:
                        _cross(W[g], T[i, b], dTb)
                        _cross(W[g], W[b], dWb)
                    else:
                        _cross(W[b], T[i, g], dTb)
                        dWb[0] = 0.0
                        dWb[1] = 0.0
                        dWb[2] = 0.0
                    _matvec(Ji, W[b], jwb)
                    _matvec(Ji, dWb, jdwb)
                    # (∂J) ω_β = ω_γ × (J ω_β) − J (ω_γ × ω_β)
                    _cross(W[g], W[b], t1)
                    _matvec(Ji, t1, dJwb)
                    _cross(W[g], jwb, t1)
                    for r in range(3):
                        dJwb[r] = t1[r] - dJwb[r]
                    val = (
                        m * (_dot(dTa, T[i, b]) + _dot(T[i, a], dTb))
                        + _dot(dWa, jwb)
                        + _dot(W[a], dJwb)
                        + _dot(W[a], jdwb)
                    )
                    dA[g, a, b] += val
    for g in range(n):
        for b in range(n):
            for a in range(b):
                dA[g, b, a] = dA[g, a, b]
    return dA


@njit
def christoffel_from(dA):
    """Christoffel symbols of the first kind (eq 7): G[α, β, γ] = Γ_αβ,γ, shape (n, n, n)."""
    n = dA.shape[0]
    G = np.empty((n, n, n))
    for a in range(n):
        for b in range(n):
            for c in range(n):
                G[a, b, c] = 0.5 * (dA[a, b, c] + dA[b, c, a] - dA[c, a, b])
    return G


@njit
def cholesky_solve_into(A, rhs, L, x):
    """Solve A x = rhs for symmetric positive definite A into x; L (n, n) scratch.

    Returns False (and x full of NaN) if A is not positive definite.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            for i in range(n):
                x[i] = np.nan
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    # forward substitution into x (L y = rhs), then back substitution in place (Lᵀ x = y)
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@njit
def cholesky_solve(A, rhs):
    """Solve A x = rhs for symmetric positive definite A (n small); NaN if A is not SPD."""
    n = A.shape[0]
    x = np.empty(n)
    cholesky_solve_into(A, rhs, np.empty((n, n)), x)
    return x


# ---------------------------------------------------------------------------------------------
# workspace: the scratch arrays of one evaluation, allocated once and reused (e.g. by RK4)


@njit
def workspace(n):
    """Scratch arrays for the ``*_into`` kernels of an n-joint chain.

    (E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3)
    """
    return (
        np.empty((n, 3)),
        np.empty((n, 3)),
        np.empty((n + 1, 3)),
        np.empty((n, 3)),
        np.empty((n, 3, 3)),
        np.empty((n, n, 3)),
        np.empty((4, 3, 3)),
        np.empty((n, n)),
        np.empty((n, n)),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty((n + 1, 3)),
        np.empty((n + 1, 3)),
        np.empty((n, 3)),
        np.empty((10, 3)),
        np.empty(3),
    )


@njit
def forward_dynamics_into(P, q, qd, tau, ws, out):
    """q̈ = A⁻¹ (Q^m + Q^g − C q̇) into out (n,), using ``ws`` (:func:`workspace`) as scratch.

    Returns False if A(q) is not positive definite (out is NaN then).
    """
    n = P.shape[0] - 1
    E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3 = ws
    kinematics_into(P, q, E, W, O, C, J, T, work)
    mass_matrix_into(P, W, J, T, A, v3)
    gravity_into(P, T, Qg)
    bias_into(P, qd, W, J, T, h, Wp, S, Td, scratch)
    for k in range(n):
        rhs[k] = tau[k] + Qg[k] - h[k]
    return cholesky_solve_into(A, rhs, L, out)


# ---------------------------------------------------------------------------------------------
# entry points (one compiled call each)


@njit
def inertia(P, q):
    """A(q), shape (n, n)."""
    n = P.shape[0] - 1
    E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3 = workspace(n)
    kinematics_into(P, q, E, W, O, C, J, T, work)
    mass_matrix_into(P, W, J, T, A, v3)
    return A.copy()


@njit
def gravity(P, q):
    """Q^g(q), shape (n,)."""
    n = P.shape[0] - 1
    E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3 = workspace(n)
    kinematics_into(P, q, E, W, O, C, J, T, work)
    gravity_into(P, T, Qg)
    return Qg.copy()


@njit
def coriolis_force(P, q, qd):
    """C(q, q̇) q̇, shape (n,)."""
    n = P.shape[0] - 1
    E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3 = workspace(n)
    kinematics_into(P, q, E, W, O, C, J, T, work)
    bias_into(P, qd, W, J, T, h, Wp, S, Td, scratch)
    return h.copy()


@njit
def inverse_dynamics_into(P, q, qd, qdd, ws, out):
    """Q^m = A q̈ + C q̇ − Q^g into out (n,), with ``ws`` (:func:`workspace`) as scratch."""
    n = P.shape[0] - 1
    E, W, O, C, J, T, work, A, L, Qg, h, rhs, Wp, S, Td, scratch, v3 = ws
    kinematics_into(P, q, E, W, O, C, J, T, work)
    mass_matrix_into(P, W, J, T, A, v3)
    gravity_into(P, T, Qg)
    bias_into(P, qd, W, J, T, h, Wp, S, Td, scratch)
    for a in range(n):
        acc = h[a] - Qg[a]
        for b in range(n):
            acc += A[a, b] * qdd[b]
        out[a] = acc


@njit
def metric_derivative(P, q):
    """∂a_αβ/∂q^γ as dA[γ, α, β], shape (n, n, n)."""
    E, W, O, C, J, T = kinematics(P, q)
    return metric_derivative_from(P, W, J, T)


@njit
def christoffel(P, q):
    """Γ_αβ,γ as G[α, β, γ], shape (n, n, n)."""
    E, W, O, C, J, T = kinematics(P, q)
    return christoffel_from(metric_derivative_from(P, W, J, T))


@njit
def coriolis_matrix(P, q, qd):
    """C(q, q̇)[γ, β] = Σ_α Γ_αβ,γ q̇^α, shape (n, n)."""
    G = christoffel(P, q)
    n = G.shape[0]
    Cm = np.zeros((n, n))
    for c in range(n):
        for b in range(n):
            acc = 0.0
            for a in range(n):
                acc += G[a, b, c] * qd[a]
            Cm[c, b] = acc
    return Cm


@njit
def forward_dynamics(P, q, qd, tau):
    """q̈ = A⁻¹ (Q^m + Q^g − C q̇), shape (n,); NaN if A(q) is not positive definite."""
    n = P.shape[0] - 1
    out = np.empty(n)
    forward_dynamics_into(P, q, qd, tau, workspace(n), out)
    return out


@njit
def inverse_dynamics(P, q, qd, qdd):
    """Q^m = A q̈ + C q̇ − Q^g, shape (n,)."""
    n = P.shape[0] - 1
    out = np.empty(n)
    inverse_dynamics_into(P, q, qd, qdd, workspace(n), out)
    return out


@njit
def computed_torque(P, q, qd, u):
    """Eq 10: A(q) u + C(q, q̇) q̇ − Q^g(q) (same as inverse dynamics with q̈ = u)."""
    return inverse_dynamics(P, q, qd, u)


@njit
def energies(P, q, qd):
    """(kinetic, potential) energy in J; potential V = −Σ m_i g·C_i (zero at the base origin)."""
    E, W, O, C, J, T = kinematics(P, q)
    A = mass_matrix_from(P, W, J, T)
    n = P.shape[0] - 1
    ke = 0.5 * (qd @ (A @ qd))
    pe = 0.0
    for i in range(n):
        pe -= P[i, 10] * _dot(P[n, 3:6], C[i])
    return ke, pe


@njit
def tool_point(P, q):
    """End-effector (tool point O_{n+1}) position in the base frame, shape (3,), m."""
    E, W, O, C, J, T = kinematics(P, q)
    return O[P.shape[0] - 1].copy()


@njit
def friction_torque(qd, viscous, coulomb, coulomb_velocity):
    """Joint friction −b q̇ − F_c tanh(q̇ / v_c) (smoothed Coulomb), shape (n,)."""
    n = qd.shape[0]
    out = np.empty(n)
    for k in range(n):
        out[k] = -viscous[k] * qd[k] - coulomb[k] * math.tanh(qd[k] / coulomb_velocity)
    return out


@njit
def _stage(P, x, v, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, out):
    n = x.shape[0]
    for k in range(n):
        tau_total[k] = tau[k]
    if friction:
        for k in range(n):
            tau_total[k] -= viscous[k] * v[k] + coulomb[k] * math.tanh(v[k] / coulomb_velocity)
    forward_dynamics_into(P, x, v, tau_total, ws, out)


@njit
def rk4_into(P, x, v, tau, viscous, coulomb, coulomb_velocity, step_s, steps, acc, ws):
    """``steps`` classical RK4 steps of length ``step_s`` with tau held, in place on x, v.

    ``acc`` receives q̈ at the end state with the same tau; ``ws`` is a :func:`workspace`.
    Returns False if the inertia matrix stopped being positive definite on the way.
    """
    n = x.shape[0]
    friction = False
    for k in range(n):
        if viscous[k] != 0.0 or coulomb[k] != 0.0:
            friction = True
    xt = np.empty(n)
    vt = np.empty(n)
    a1 = np.empty(n)
    a2 = np.empty(n)
    a3 = np.empty(n)
    a4 = np.empty(n)
    k2x = np.empty(n)
    k3x = np.empty(n)
    tau_total = np.empty(n)
    half = 0.5 * step_s
    sixth = step_s / 6.0
    for _ in range(steps):
        _stage(P, x, v, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, a1)
        for k in range(n):
            xt[k] = x[k] + half * v[k]
            vt[k] = v[k] + half * a1[k]
        for k in range(n):
            k2x[k] = vt[k]
        _stage(P, xt, vt, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, a2)
        for k in range(n):
            xt[k] = x[k] + half * k2x[k]
            vt[k] = v[k] + half * a2[k]
        for k in range(n):
            k3x[k] = vt[k]
        _stage(P, xt, vt, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, a3)
        for k in range(n):
            xt[k] = x[k] + step_s * k3x[k]
            vt[k] = v[k] + step_s * a3[k]
        _stage(P, xt, vt, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, a4)
        for k in range(n):
            x[k] += sixth * (v[k] + 2.0 * k2x[k] + 2.0 * k3x[k] + vt[k])
            v[k] += sixth * (a1[k] + 2.0 * a2[k] + 2.0 * a3[k] + a4[k])
    _stage(P, x, v, tau, viscous, coulomb, coulomb_velocity, friction, ws, tau_total, acc)
    ok = True
    for k in range(n):
        if not (math.isfinite(x[k]) and math.isfinite(v[k]) and math.isfinite(acc[k])):
            ok = False
    return ok


@njit
def rk4_steps(P, q, qd, tau, viscous, coulomb, coulomb_velocity, step_s, steps):
    """Integrate ``steps`` classical RK4 steps of length ``step_s`` with tau held.

    Returns (q, qd, qdd) at the end; qdd evaluated at the end state with the same tau.
    """
    n = q.shape[0]
    x = q.copy()
    v = qd.copy()
    acc = np.empty(n)
    rk4_into(P, x, v, tau, viscous, coulomb, coulomb_velocity, step_s, steps, acc, workspace(n))
    return x, v, acc


@njit
def plant_outputs(P, state, inputs, viscous, coulomb, coulomb_velocity, out):
    """Outputs of a plant at its state and current inputs, in place.

    Parameters:
        state: (2n,) [q, q̇]; inputs: (2n,) [τ, τ_dist]; out: (3n + 3,) ← [q, q̇, q̈, tool point].
    Returns False if a value is not finite.
    """
    n = P.shape[0] - 1
    ws = workspace(n)
    tau = np.empty(n)
    for k in range(n):
        tau[k] = inputs[k] + inputs[n + k]
        if coulomb[k] != 0.0 or viscous[k] != 0.0:
            tau[k] -= viscous[k] * state[n + k] + coulomb[k] * math.tanh(state[n + k] / coulomb_velocity)
    acc = np.empty(n)
    forward_dynamics_into(P, state[:n], state[n:], tau, ws, acc)
    O = ws[2]  # joint points at this state, computed by forward_dynamics_into
    ok = True
    for k in range(n):
        out[k] = state[k]
        out[n + k] = state[n + k]
        out[2 * n + k] = acc[k]
        ok = ok and math.isfinite(acc[k])
    for r in range(3):
        out[3 * n + r] = O[n, r]
    return ok


@njit
def plant_step(P, state, inputs, viscous, coulomb, coulomb_velocity, duration_s, max_substep_s, out):
    """Advance a plant over ``duration_s`` with [τ + τ_dist] held (RK4), then fill its outputs.

    ``state`` (2n,) [q, q̇] is updated in place only if the result is finite; ``out`` as in
    :func:`plant_outputs`. Returns False (state unchanged) on a non-finite result.
    """
    n = P.shape[0] - 1
    steps = max(1, int(math.ceil(duration_s / max_substep_s - 1e-9)))
    x = state[:n].copy()
    v = state[n:].copy()
    tau = np.empty(n)
    for k in range(n):
        tau[k] = inputs[k] + inputs[n + k]
    acc = np.empty(n)
    ws = workspace(n)
    if not rk4_into(P, x, v, tau, viscous, coulomb, coulomb_velocity, duration_s / steps, steps, acc, ws):
        return False
    for k in range(n):
        state[k] = x[k]
        state[n + k] = v[k]
    O = ws[2]  # joint points at the end state: rk4_into's last stage evaluated the dynamics there
    for k in range(n):
        out[k] = x[k]
        out[n + k] = v[k]
        out[2 * n + k] = acc[k]
    for r in range(3):
        out[3 * n + r] = O[n, r]
    return True
