"""NumPy reference of the 2D MLS map (Schaefer, McPhail, Warren 2006; METHOD.md 3).

Written from the paper's formulas, in float64, vectorised over the points: the weights
(5), the centroids p*, q*, the 2x2 matrices A_i of (6) built explicitly, and the affine
closed form with its two 2x2 sums. Row vectors throughout, as in the paper.

Degenerate cases follow :mod:`clfluid.deform.mls` (a point on a handle returns its q;
rigid with a direction-less F translates; affine with singular covariance uses the
similarity fit).
"""

import numpy as np

EPS2 = 1e-10  # cells^2: a point this close to a handle sits on it
AFFINE_DET_REL = 1e-5
RIGID_REL = 1e-10
QSPREAD_REL = 1e-12


def perp(a):
    """(x, y)^perp = (-y, x), along the last axis."""
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def mls(points, p, q, variant="rigid", alpha=1.0):
    """f(v) for points (m, 2) and handles p -> q (n, 2); returns (m, 2) float64."""
    v = np.asarray(points, np.float64)[:, None, :]          # (m, 1, 2)
    p = np.asarray(p, np.float64)[None]                     # (1, n, 2)
    q = np.asarray(q, np.float64)[None]
    d2 = np.sum((p - v) ** 2, axis=-1)                      # (m, n)
    on_handle = d2.min(axis=1) < EPS2
    with np.errstate(divide="ignore"):
        w = 1.0 / np.maximum(d2, EPS2) ** alpha             # (5); clamp only for the
    W = w.sum(axis=1, keepdims=True)                        # points replaced below
    p_star = (w[..., None] * p).sum(axis=1) / W             # (m, 2)
    q_star = (w[..., None] * q).sum(axis=1) / W
    ph = p - p_star[:, None]                                # (m, n, 2)
    qh = q - q_star[:, None]
    d = v[:, 0] - p_star                                    # v - p*, (m, 2)

    # A_i = w_i [p^_i ; -p^_i^perp] [v - p* ; -(v - p*)^perp]^T
    left = np.stack([ph, -perp(ph)], axis=-2)               # (m, n, 2, 2), rows
    right = np.stack([d, -perp(d)], axis=-2)                # (m, 2, 2), rows
    A = w[..., None, None] * np.einsum("mnrk,mck->mnrc", left, right)
    F = np.einsum("mnr,mnrc->mc", qh, A)                    # sum_i q^_i A_i
    mu_s = np.sum(w * np.sum(ph * ph, axis=-1), axis=1)     # sum w p^ p^^T

    if variant == "rigid":
        normF = np.linalg.norm(F, axis=1)
        trP = mu_s
        trQ = np.sum(w * np.sum(qh * qh, axis=-1), axis=1)
        normd = np.linalg.norm(d, axis=1)
        ok = normF ** 2 > RIGID_REL * normd ** 2 * trP * trQ
        # all q_i (numerically) equal: F's direction would be rounding noise
        ok &= trQ > QSPREAD_REL * W[:, 0] * (np.sum(q_star ** 2, axis=1) + 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(ok[:, None], normd[:, None] * F / normF[:, None], d) + q_star
    elif variant == "similarity":
        f = F / mu_s[:, None] + q_star
    elif variant == "affine":
        P = np.einsum("mn,mna,mnb->mab", w, ph, ph)         # sum p^_i^T w_i p^_i
        C = np.einsum("mn,mna,mnb->mab", w, ph, qh)         # sum p^_j^T w_j q^_j
        det = np.linalg.det(P)
        regular = det > AFFINE_DET_REL * np.trace(P, axis1=1, axis2=2) ** 2
        Pr = np.where(regular[:, None, None], P, np.eye(2))
        fa = np.einsum("ma,mab->mb", d, np.linalg.solve(Pr, C)) + q_star
        fs = F / mu_s[:, None] + q_star
        f = np.where(regular[:, None], fa, fs)
    else:
        raise ValueError(f"variant: unknown {variant!r}")

    nearest = np.argmin(d2, axis=1)
    return np.where(on_handle[:, None], q[0][nearest], f)
