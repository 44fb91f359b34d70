"""The colour matrix of Khungurn et al. 2015 (supplementary Section 4): the chart's patches fitted, white matched exactly.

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

The objective "ciede2000" keeps the parameterisation and so the white: it
minimises the weighted mean CIEDE2000 (`calib.objectives`) over the six z's,
started from the least-squares ones. Users judge the fit in ΔE00, and least
squares in linear RGB weighs the bright patches' errors far above the dark
ones' that the eye sees as large.
"""

from __future__ import annotations

import numpy as np

MIN_PATCHES = 6
OBJECTIVES = ("lsq", "ciede2000")
# The patches' spread away from the white, relative to their size, below which the matrix is singular: about
# ten times the rounding of a float32 photograph's patch means, so nothing a photograph resolves is refused.
MIN_RELATIVE_SPREAD = 1e-6
_CHANNELS = "RGB"


class CalibrationError(ValueError):
    """The patches cannot determine a matrix; the message says why."""


def solve_white_constrained(camera_rgb, target_rgb, white_index: int, weights=None, *, objective: str = "lsq",
                            reference_white: float | None = None) -> np.ndarray:  # fmt: skip
    """The 3x3 M (target = M @ camera) with M a_w = b_w exactly that best fits the other patches.

    `camera_rgb`, `target_rgb`: N x 3 arrays of the valid patches (N >= 6), linear, the target in
    Rec.709 (D65); `white_index`: the anchor patch's row; `weights`: N non-negative weights (0 leaves a
    patch out). `objective`: "lsq" minimises the weighted squared error (the closed form); "ciede2000"
    the weighted mean CIEDE2000 between M a_i and b_i in CIELAB with D65 as white at luminance
    `reference_white` (Rec.709 Y in the target's units: Lab's Y_n), as `calib.calibrate` reports ΔE.
    `reference_white` None: the anchor is taken for the chart's white patch, Y_n its luminance over the
    BabelColor Average white's Y under D65 (about 0.9), `calibrate_chart`'s scale when it anchors on the
    white; pass `calibrate_chart`'s own otherwise. The least-squares objective ignores it.

    >>> camera = np.array([[1, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1]], float)
    >>> truth = np.array([[1.2, -0.1, 0.0], [0.05, 0.9, 0.1], [0.0, -0.2, 1.3]])
    >>> M = solve_white_constrained(camera, camera @ truth.T, white_index=0)
    >>> bool(np.allclose(M, truth))
    True

    With no exact matrix, the ΔE objective trades squared error for mean ΔE00, and keeps the white:

    >>> from calib.objectives import mean_delta_e_2000, reference_white_of
    >>> target = camera @ truth.T * (1 + 0.2 * np.sin(np.arange(18.0))).reshape(6, 3)
    >>> target[0] = camera[0] @ truth.T
    >>> y_n = reference_white_of(target[0])  # the default: the anchor is the chart's white
    >>> [round(mean_delta_e_2000(solve_white_constrained(camera, target, 0, objective=name), camera, target, y_n), 2)
    ...  for name in ("lsq", "ciede2000")]
    [7.32, 2.11]
    >>> M = solve_white_constrained(camera, target, 0, objective="ciede2000")
    >>> bool(np.linalg.norm(M @ camera[0] - target[0]) <= 1e-14 * np.linalg.norm(target[0]))
    True
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective {objective!r}: expected one of {', '.join(OBJECTIVES)}")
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
    particular = anchor * (1.0 / 3.0)  # m0 . anchor = 1 (b_w normalised is 1)
    sqrt_w = np.sqrt(w)[:, None]
    design = (a_n @ basis) * sqrt_w  # N x 2
    _refuse_singular(design[w > 0], basis, float(np.linalg.norm(a_n * sqrt_w)))
    z = np.empty((3, 2))
    for k in range(3):
        residual = (b_n[:, k] - a_n @ particular) * sqrt_w[:, 0]
        z[k], *_ = np.linalg.lstsq(design, residual, rcond=None)

    def matrices_of(parameters: np.ndarray) -> np.ndarray:  # P x 6 -> P x 3 x 3, M a_w = b_w for every one
        rows = particular + parameters.reshape(-1, 3, 2) @ basis.T
        # Undo the normalisation: b = diag(b_w) M_n diag(1 / a_w) a.
        return (b_white[:, None] * rows) / a_white

    if objective == "ciede2000":
        from calib.objectives import minimise_mean_delta_e, reference_white_of

        y_n = reference_white_of(b_white) if reference_white is None else float(reference_white)
        if not (np.isfinite(y_n) and y_n > 0):
            raise CalibrationError(f"reference_white {reference_white}: expected a positive luminance")
        # The anchor is matched by every candidate: it adds nothing but a kink at ΔE 0.
        used = (w > 0) & (np.arange(count) != white_index)
        z = minimise_mean_delta_e(matrices_of, z.ravel(), a[used], b[used], y_n, w[used]).reshape(3, 2)
    return matrices_of(z.ravel())[0]


def _refuse_singular(design: np.ndarray, basis: np.ndarray, size: float) -> None:
    """Refuse patches that do not determine the matrix, saying how: too few colours, or two camera channels
    that move together."""
    if len(design) < 2:
        raise CalibrationError(f"only {len(design)} weighted patches: the matrix is singular")
    _, spread, directions = np.linalg.svd(design, full_matrices=False)
    relative = spread / max(size, np.finfo(float).tiny)
    if relative[1] > MIN_RELATIVE_SPREAD:
        return
    if relative[0] <= MIN_RELATIVE_SPREAD:
        raise CalibrationError(
            "the patches' colours do not vary enough away from the white: every patch is the white's colour at"
            f" another brightness (relative spread {relative[0]:.1e}, at least {MIN_RELATIVE_SPREAD:.0e} is needed);"
            " the matrix is singular"
        )
    # One direction left: in camera RGB relative to the white, the combination no patch varies in.
    flat = basis @ directions[1]
    order = np.argsort(-np.abs(flat))
    if np.abs(flat[order[2]]) < 0.25 * np.abs(flat[order[1]]) and flat[order[0]] * flat[order[1]] < 0:
        i, j = sorted(order[:2])
        cause = (f"camera channels {_CHANNELS[i]} and {_CHANNELS[j]} move together on every patch (relative to the"
                 " white): the camera cannot tell them apart here")  # fmt: skip
    else:
        shown = ", ".join(f"{v:+.2f}" for v in flat)
        cause = f"the patches vary in one direction only away from the white (none along camera RGB ({shown}))"
    raise CalibrationError(
        f"{cause}; relative spread {relative[1]:.1e}, at least {MIN_RELATIVE_SPREAD:.0e} is needed: the matrix is"
        " singular"
    )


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
