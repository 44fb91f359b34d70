"""The seed's colour matrix (Section 4): least squares over the chart's patches, white matched exactly.

    minimise  sum_i w_i || M a_i - b_i ||^2   subject to   M a_w = b_w,

a_i the photograph's camera RGB of patch i, b_i the rendered chart's RGB, w the
white patch. Convention: column vectors, `target = M @ camera`; for an image of
H x W x 3 pixels, `apply_matrix(image, M) = image @ M.T`.

The constraint leaves each row m_k of M free only in the plane orthogonal to
a_w: m_k = b_wk a_w / |a_w|^2 + N z_k with N an orthonormal basis of that plane,
and z_k is an ordinary (weighted) least-squares solve. That is the closed form
(the same as the KKT system's), the constraint holds to rounding, and dividing
a and b by their white first keeps the system well conditioned whatever the
exposure.
"""

from __future__ import annotations

import numpy as np

MIN_PATCHES = 6


class CalibrationError(ValueError):
    """The patches cannot determine a matrix; the message says why."""


def solve_white_constrained(camera_rgb, target_rgb, white_index: int, weights=None) -> np.ndarray:
    """The 3x3 M (target = M @ camera) minimising the weighted squared error with M a_w = b_w exactly.

    `camera_rgb`, `target_rgb`: N x 3 arrays of the valid patches (N >= 6);
    `white_index`: the anchor patch's row; `weights`: N non-negative weights.

    >>> camera = np.array([[1, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1]], float)
    >>> truth = np.array([[1.2, -0.1, 0.0], [0.05, 0.9, 0.1], [0.0, -0.2, 1.3]])
    >>> M = solve_white_constrained(camera, camera @ truth.T, white_index=0)
    >>> bool(np.allclose(M, truth))
    True
    """
    a = np.asarray(camera_rgb, dtype=float)
    b = np.asarray(target_rgb, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise CalibrationError(f"expected two N x 3 arrays of the same shape, got {a.shape} and {b.shape}")
    count = len(a)
    if count < MIN_PATCHES:
        raise CalibrationError(f"only {count} valid patches; at least {MIN_PATCHES} are needed for a 3x3 matrix")
    if not 0 <= white_index < count:
        raise CalibrationError(f"white_index {white_index} is not one of the {count} patches")
    w = np.ones(count) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (count,) or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise CalibrationError(f"weights: expected {count} finite values >= 0")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise CalibrationError("patch colours must be finite")
    a_white, b_white = a[white_index], b[white_index]
    if np.any(a_white <= 0) or np.any(b_white <= 0):
        raise CalibrationError(
            f"the anchor patch {white_index} must be positive in every channel: {a_white}, {b_white}"
        )
    # Condition: both sides divided by their white, channel by channel (diagonal, undone below).
    a_n, b_n = a / a_white, b / b_white
    anchor = np.ones(3)  # a_w after normalisation
    basis = np.linalg.svd(anchor[None, :])[2][1:].T  # 3 x 2, orthonormal, orthogonal to the anchor
    sqrt_w = np.sqrt(w)[:, None]
    design = (a_n @ basis) * sqrt_w  # N x 2
    # Unique only if the patches vary in both directions the constraint leaves free.
    singular_values = np.linalg.svd(design[w > 0], compute_uv=False)
    if len(singular_values) < 2 or singular_values[1] <= 1e-9 * np.linalg.norm(a_n * sqrt_w):
        raise CalibrationError("the patches' colours do not vary enough away from the white: the matrix is singular")
    m_normalised = np.empty((3, 3))
    for k in range(3):
        particular = anchor * (1.0 / 3.0)  # m0 . anchor = 1 (b_w normalised is 1)
        residual = (b_n[:, k] - a_n @ particular) * sqrt_w[:, 0]
        z, *_ = np.linalg.lstsq(design, residual, rcond=None)
        m_normalised[k] = particular + basis @ z
    # Undo the normalisation: b = diag(b_w) M_n diag(1 / a_w) a.
    return (b_white[:, None] * m_normalised) / a_white[None, :]


def apply_matrix(image, matrix) -> np.ndarray:
    """`matrix` (3x3, target = M @ camera) applied to every pixel of an ... x 3 image, in float32."""
    image = np.asarray(image)
    if image.shape[-1] != 3:
        raise ValueError(f"expected an image with 3 channels last, got shape {image.shape}")
    return (image.astype(np.float32, copy=False) @ np.asarray(matrix, dtype=np.float32).T).astype(np.float32)


def white_residual(matrix, camera_white, target_white) -> float:
    """Relative residual |M a_w - b_w| / |b_w| of the white constraint."""
    b = np.asarray(target_white, dtype=float)
    return float(np.linalg.norm(np.asarray(matrix) @ np.asarray(camera_white, dtype=float) - b) / np.linalg.norm(b))
